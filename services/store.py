"""Per-user persistence: sessions, demonstrations, guesses and model versions in one SQLite
file. It has one writer per role: the goal-learner (sessions, demos, goal models) and the
legibility service (guesses, observer models); `assist models` and the benchmarks read it.
`Store(path, writer=True)` holds the role's writer lock (services/locks.py) for its
lifetime: a second writer of a role is refused (`StoreLocked`) and told who holds the file.
Readers take no such lock.

The schema is made and upgraded by the migrations of services/migrations.py, one process at
a time (the schema lock); the file runs in WAL mode, so readers (another process, `assist
models`) never block the writer. Every write that must be whole (a demo, a model version
and the pointer to it) is one transaction: a crash leaves the old state or the new one,
never half of one.

Trajectories are stored compactly and exactly (services/demo_columns.py): a demo read back
equals the one written, bit for bit.

The path: `--db`, else $ASSIST_DB, else $XDG_DATA_HOME/assist/assist.db (by default
~/.local/share/assist/assist.db).
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import sqlite3
from pathlib import Path

import numpy as np

from protocols.messages import OBSERVER, timestamp
from services.demo_columns import columns_of, decode_columns, encode_columns
from services.locks import release_writer_lock, take_writer_lock, writer_holder
from services.migrations import open_at_current_schema

DB_ENV = "ASSIST_DB"
SESSION_COLUMNS = (
    "user",
    "session",
    "seed",
    "difficulty",
    "arbitration",
    "policy",
    "clock",
    "started_at",
    "ended_at",
    "outcome",
    "episodes",
)


class StoreError(ValueError):
    """A request the store refuses: an unknown user, model or version, or a bad demo."""


class StoreLocked(StoreError):
    """Another writer holds the store: one writer per file, so two learners cannot
    interleave versions."""


def default_path() -> Path:
    if os.environ.get(DB_ENV):
        return Path(os.environ[DB_ENV])
    base = os.environ.get("XDG_DATA_HOME") or Path.home() / ".local" / "share"
    return Path(base) / "assist" / "assist.db"


def existing_path(given: str | Path | None) -> Path:
    """The store a command that only reads (or manages) it opens: it must be there already,
    so that a mistyped path is an error, not a new empty store. StoreError names the path
    and what chose it (--db, $ASSIST_DB, or the default)."""
    path = Path(given) if given is not None else default_path()
    if path.is_file():
        return path
    if given is not None:
        origin = "given by --db"
    elif os.environ.get(DB_ENV):
        origin = f"from ${DB_ENV}"
    else:
        origin = f"the default store; choose one with --db or ${DB_ENV}"
    what = "is a folder, not a store" if path.is_dir() else "does not exist"
    raise StoreError(
        f"{path} {what} ({origin}); stores are made by `assist up`, `assist demo` and "
        "`assist simulate`"
    )


def _model_texts(params: dict, metrics: dict) -> tuple[str, str]:
    """A model's params and metrics as stored: strict JSON (NaN refused with ValueError)."""
    return json.dumps(params, allow_nan=False), json.dumps(metrics, allow_nan=False)


class Store:
    """One SQLite file of every user's records. Open one per thread or process; `writer`:
    hold the file's writer lock for `role` until close (StoreLocked if another writer of
    that role has it)."""

    def __init__(
        self, path: str | Path | None = None, writer: bool = False, role: str = "goal-learner"
    ):
        self.path = Path(path) if path is not None else default_path()
        memory = str(self.path) == ":memory:"
        self._writer_lock: int | None = None
        self._role = role
        if not memory:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            if writer:
                try:
                    self._writer_lock = take_writer_lock(self.path, role)
                except BlockingIOError:
                    holder = writer_holder(self.path, role)
                    raise StoreLocked(f"{self.path} is already written by {holder}") from None
        try:
            self.db = open_at_current_schema(None if memory else self.path)
        except sqlite3.DatabaseError as exc:  # not a store, or one we cannot upgrade
            self._release()
            raise StoreError(f"cannot open {self.path} as a store: {exc}") from None
        except BaseException:
            self._release()
            raise

    def close(self) -> None:
        self.db.close()
        self._release()

    def _release(self) -> None:
        """Give up the writer lock, its file removed (a stale pid would mislead)."""
        if self._writer_lock is not None:
            release_writer_lock(self.path, self._role, self._writer_lock)
            self._writer_lock = None

    @contextlib.contextmanager
    def _transaction(self):
        """One write, whole or not at all. (sqlite-utils' own writes commit as they go, so
        writes inside use plain SQL.)"""
        conn = self.db.conn
        conn.execute("BEGIN IMMEDIATE")
        try:
            yield conn
        except BaseException:
            conn.rollback()
            raise
        conn.commit()

    @staticmethod
    def _insert(conn, table: str, row: dict, verb: str = "INSERT") -> int:
        columns = ", ".join(f"[{c}]" for c in row)
        marks = ", ".join("?" for _ in row)
        cursor = conn.execute(
            f"{verb} INTO [{table}] ({columns}) VALUES ({marks})", list(row.values())
        )
        return cursor.lastrowid

    def __enter__(self) -> Store:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # --- users and sessions ----------------------------------------------------------------

    @staticmethod
    def _ensure_user(conn, user: str) -> None:
        conn.execute(
            "INSERT OR IGNORE INTO users (name, created_at) VALUES (?, ?)", [user, timestamp()]
        )

    def users(self) -> list[str]:
        """The participants: not the store's own entries under a name no participant can
        have (`@population`, services/population.py)."""
        rows = self.db["users"].rows_where("name NOT LIKE '@%'", order_by="name")
        return [row["name"] for row in rows]

    def _known(self, user: str) -> None:
        if not self.db["users"].count_where("name = ?", [user]):
            raise StoreError(f"unknown user {user!r}")

    def record_session(self, record: dict) -> None:
        """A session's record (an `assist.session.record/1` body): made at its start,
        completed at its end."""
        row = {k: record[k] for k in SESSION_COLUMNS}
        row["scene"] = json.dumps(record["scene"])
        row["camera"] = json.dumps(record.get("camera"))  # "null" where none was given
        with self._transaction() as conn:
            self._ensure_user(conn, record["user"])
            self._insert(conn, "sessions", row, "INSERT OR REPLACE")

    def sessions(self, user: str) -> list[dict]:
        self._known(user)
        rows = self.db["sessions"].rows_where("user = ?", [user], order_by="started_at")
        return [
            {**row, **{k: json.loads(row[k]) if row[k] else None for k in ("scene", "camera")}}
            for row in rows
        ]

    # --- demonstrations --------------------------------------------------------------------

    def add_demo(
        self,
        demo: dict,
        weight: float = 1.0,
        reason: str = "",
        model: tuple[str, dict, dict] | None = None,
        feedback: dict | None = None,
    ) -> tuple[int, int | None]:
        """Store a validated demo message body and, with `model` (kind, params, metrics),
        the model version learned from it, and with `feedback` (an assist.feedback/1 body)
        the feedback the episode got, in one transaction: a crash leaves all or none (a
        demo stored without its version would be a duplicate when re-sent, and the version
        never made). A demo whose `demo_id` is stored already writes nothing. Returns (the
        demo's row id, the new version or None)."""
        if demo["ticks"] < 1:
            raise StoreError("an empty demo (no ticks) is not stored")
        for name in columns_of(demo):
            if len(demo[name]) != demo["ticks"]:
                raise StoreError(
                    f"demo column {name!r} has {len(demo[name])} rows, not {demo['ticks']}"
                )
        try:
            shapes, data = encode_columns(demo)
        except ValueError as exc:  # a NaN or an infinity in it
            raise StoreError(str(exc)) from None
        if model is not None:  # a NaN in it is refused before anything is written
            kind, params, metrics = model
            texts = (kind, *_model_texts(params, metrics))
        feedback_text = None if feedback is None else json.dumps(feedback, allow_nan=False)
        with self._transaction() as conn:
            if demo.get("demo_id") is not None:
                stored = conn.execute(
                    "SELECT id FROM demos WHERE demo_id = ?", [demo["demo_id"]]
                ).fetchone()
                if stored:
                    return stored[0], None
            self._ensure_user(conn, demo["user"])
            session_started_at = conn.execute(  # the record of the session it was made in
                "SELECT MAX(started_at) FROM sessions WHERE user = ? AND session = ?",
                [demo["user"], demo["session"]],
            ).fetchone()[0]
            row = {
                "demo_id": demo.get("demo_id"),
                "session_started_at": session_started_at,
                "user": demo["user"],
                "session": demo["session"],
                "episode": demo["episode"],
                "outcome": demo["outcome"],
                "at_goal": demo["at_goal"],
                "ticks": demo["ticks"],
                "dt": demo["dt"],
                "arbitration": demo["arbitration"],
                "clock": demo["clock"],
                "goals": json.dumps(demo["goals"]),
                "shapes": json.dumps(shapes),
                "data": data,
                "created_at": timestamp(),
                "weight": float(weight),
                "weight_reason": reason,
                "scene": json.dumps(demo.get("scene")),
                "model_version": demo.get("model_version"),
                "camera": json.dumps(demo.get("camera")),
                "trial": json.dumps(demo.get("trial")),
            }
            row_id = self._insert(conn, "demos", row)
            version = (
                None
                if model is None
                else self._new_version(conn, demo["user"], *texts, learned_from=row_id)
            )
            if feedback is not None:
                self._insert(
                    conn,
                    "feedback",
                    {
                        "user": demo["user"],
                        "session": demo["session"],
                        "episode": demo["episode"],
                        "demo": row_id,
                        "demo_id": demo.get("demo_id"),
                        "settled_at": feedback["live"]["settled_at"],
                        "reference_settled_at": feedback["reference"]["settled_at"],
                        "tip_kind": feedback["tip_kind"],
                        "body": feedback_text,
                        "created_at": feedback["created_at"],
                    },
                )
        return row_id, version

    def has_demo(self, demo_id: str) -> bool:
        """Whether a demo of this id is stored (a re-sent demo is not learned from again)."""
        query = "SELECT 1 FROM demos WHERE demo_id = ?"
        return self.db.execute(query, [demo_id]).fetchone() is not None

    def demo(self, demo_id: int, arrays: bool = False) -> dict:
        rows = list(self.db["demos"].rows_where("id = ?", [demo_id]))
        if not rows:
            raise StoreError(f"no demo {demo_id}")
        return self._demo_of(rows[0], arrays)

    def demos(self, user: str, arrays: bool = False, columns: bool = True) -> list[dict]:
        """A user's demos in the order they were stored (`arrays`: columns as numpy arrays;
        `columns` False: without the trajectories, only what describes each demo)."""
        self._known(user)
        rows = self.db["demos"].rows_where("user = ?", [user], order_by="id")
        return [self._demo_of(r, arrays, columns) for r in rows]

    @staticmethod
    def _demo_of(row: dict, arrays: bool = False, columns: bool = True) -> dict:
        out = {
            k: row[k]
            for k in (
                "id",
                "demo_id",
                "user",
                "session",
                "episode",
                "outcome",
                "at_goal",
                "ticks",
                "dt",
                "arbitration",
                "clock",
                "weight",
                "weight_reason",
                "created_at",
            )
        }
        out["session_started_at"] = row.get("session_started_at")
        out["goals"] = json.loads(row["goals"])
        for name in ("scene", "camera", "trial"):
            out[name] = json.loads(row[name]) if row.get(name) else None
        out["model_version"] = row.get("model_version")
        if columns:
            out.update(decode_columns(json.loads(row["shapes"]), row["data"], arrays))
        return out

    # --- model versions --------------------------------------------------------------------

    def save_model(
        self, user: str, kind: str, params: dict, metrics: dict, learned_from: int | None = None
    ) -> int:
        """A new version of a user's model, made current, in one transaction (`learned_from`:
        the row id of the newest demo it learned from)."""
        texts = _model_texts(params, metrics)
        with self._transaction() as conn:
            return self._new_version(conn, user, kind, *texts, learned_from=learned_from)

    def _new_version(
        self,
        conn,
        user: str,
        kind: str,
        params: str,
        metrics: str,
        learned_from: int | None = None,
    ) -> int:
        """Inside a transaction: the user's next version of `kind`, made current;
        `learned_from`: the demo it was learned from."""
        self._ensure_user(conn, user)
        latest = conn.execute(
            "SELECT MAX(version) FROM models WHERE user = ? AND kind = ?", [user, kind]
        ).fetchone()[0]
        version = (latest or 0) + 1
        row = {
            "user": user,
            "kind": kind,
            "version": version,
            "params": params,
            "metrics": metrics,
            "created_at": timestamp(),
            "demo": learned_from,
        }
        self._insert(conn, "models", row)
        self._insert(
            conn,
            "current_models",
            {"user": user, "kind": kind, "version": version},
            "INSERT OR REPLACE",
        )
        return version

    def model(self, user: str, kind: str, version: int | None = None) -> dict:
        """The current version of a user's model (or the one asked for)."""
        self._known(user)
        if version is None:
            rows = list(self.db["current_models"].rows_where("user = ? AND kind = ?", [user, kind]))
            if not rows:
                raise StoreError(f"user {user!r} has no {kind!r} model yet")
            version = rows[0]["version"]
        rows = list(
            self.db["models"].rows_where(
                "user = ? AND kind = ? AND version = ?", [user, kind, version]
            )
        )
        if not rows:
            raise StoreError(f"user {user!r} has no {kind!r} model version {version}")
        return self._model_of(rows[0], current=self._current_version(user, kind))

    def _current_version(self, user: str, kind: str) -> int | None:
        rows = list(self.db["current_models"].rows_where("user = ? AND kind = ?", [user, kind]))
        return rows[0]["version"] if rows else None

    @staticmethod
    def _model_of(row: dict, current: int | None) -> dict:
        return {
            "user": row["user"],
            "kind": row["kind"],
            "version": row["version"],
            "params": json.loads(row["params"]),
            "metrics": json.loads(row["metrics"]),
            "created_at": row["created_at"],
            "current": row["version"] == current,
            "learned_from": row.get("demo"),
        }

    def history(self, user: str, kind: str | None = None) -> list[dict]:
        self._known(user)
        where, args = (
            ("user = ?", [user]) if kind is None else ("user = ? AND kind = ?", [user, kind])
        )
        rows = list(self.db["models"].rows_where(where, args, order_by="kind, version"))
        return [self._model_of(r, self._current_version(r["user"], r["kind"])) for r in rows]

    def current_models(self) -> list[dict]:
        rows = self.db["current_models"].rows_where(order_by="user, kind")
        return [self.model(r["user"], r["kind"], r["version"]) for r in rows]

    def rollback(self, user: str, kind: str, version: int) -> dict:
        """Make an earlier version current again (the later ones stay in the history)."""
        model = self.model(user, kind, version)
        with self._transaction() as conn:
            self._insert(
                conn,
                "current_models",
                {"user": user, "kind": kind, "version": version},
                "INSERT OR REPLACE",
            )
        return {**model, "current": True}

    def feedback(self, user: str) -> list[dict]:
        """A user's feedback reports (assist.feedback/1 bodies), oldest first; none for a
        user the store does not know."""
        if user not in self.users():
            return []
        rows = self.db["feedback"].rows_where("user = ?", [user], order_by="id")
        return [json.loads(r["body"]) for r in rows]

    def reference_settled(self, user: str) -> list[float]:
        """A user's t_c under the reference predictor, episode by episode, oldest first: their
        record for the next report, read from its column (not the reports' bodies)."""
        rows = self.db.execute(
            "SELECT reference_settled_at FROM feedback WHERE user = ? ORDER BY id", [user]
        ).fetchall()
        return [r[0] for r in rows]

    # --- guesses ---------------------------------------------------------------------------

    def add_guess(self, guess: dict, params: dict, metrics: dict) -> int:
        """A guess and the observer model version it made, in one transaction; returns the
        version. `guess`: user, session, query_index, query (dict), features (G x C at the
        stop, C the cue bank's; n x G x C for a press when sure: the checkpoints before it,
        then the press), answer (a goal index, or the number of goals for "not sure"),
        confidence and pressed_at (None for a guess at the robot's stop)."""
        features = np.asarray(guess["features"], dtype=float)
        if not np.all(np.isfinite(features)) or not math.isfinite(guess["confidence"]):
            raise StoreError("a guess's features and confidence must be finite")
        texts = _model_texts(params, metrics)
        with self._transaction() as conn:
            version = self._new_version(conn, guess["user"], OBSERVER, *texts)
            row = {
                "user": guess["user"],
                "session": guess["session"],
                "query_index": int(guess["query_index"]),
                "query": json.dumps(guess["query"], allow_nan=False),
                "features": json.dumps(features.tolist()),
                "answer": int(guess["answer"]),
                "confidence": float(guess["confidence"]),
                "pressed_at": guess.get("pressed_at"),
                "model_version": version,
                "created_at": timestamp(),
            }
            self._insert(conn, "guesses", row)
        return version

    def guesses(self, user: str) -> list[dict]:
        """A user's guesses in the order they came."""
        self._known(user)
        rows = self.db["guesses"].rows_where("user = ?", [user], order_by="id")
        return [
            {**r, "query": json.loads(r["query"]), "features": json.loads(r["features"])}
            for r in rows
        ]

    def export(self, user: str) -> dict:
        """Everything stored for a user, as JSON-ready data."""
        return {
            "user": user,
            "sessions": self.sessions(user),
            "models": self.history(user),
            "demos": self.demos(user),
            "guesses": self.guesses(user),
            "feedback": self.feedback(user),
        }
