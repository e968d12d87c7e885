"""Per-user persistence: sessions, demonstrations, guesses and model versions in one SQLite
file. It has one writer per role: the goal-learner (sessions, demos, goal models) and the
legibility service (guesses, observer models); `assist models` and the benchmarks read it.
`Store(path, writer=True)` holds an exclusive lock on `<file>-writer.lock` for its lifetime
(`role="legibility"`: `<file>-writer-legibility.lock`; a flock, released when the process
dies), with the holder's pid and host in it: a second writer of a role is refused
(`StoreLocked`) and told who holds the file. Readers take no such lock. A lock file is
there only while it is held: its holder removes it before letting go.

The schema is made and upgraded by sqlite-utils migrations, one process at a time (a brief
flock on `<file>-schema.lock`: two processes opening a new file at once would otherwise race
to create it, and one would fail with `database is locked`); the file runs in WAL mode, so
readers (another process, `assist models`) never block the writer. Every write that must
be whole (a demo, a model version and the pointer to it) is one transaction: a crash leaves
the old state or the new one, never half of one.

Trajectories are stored compactly and exactly: each column as little-endian float64 bytes,
zlib-compressed, with its shape in the row, so a demo read back equals the one written, bit
for bit.

The path: `--db`, else $ASSIST_DB, else $XDG_DATA_HOME/assist/assist.db (by default
~/.local/share/assist/assist.db).
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import math
import os
import socket
import sqlite3
import time
import zlib
from pathlib import Path

import numpy as np
from sqlite_utils import Database
from sqlite_utils.migrations import Migrations

from protocols.messages import GOAL_WEIGHTS, MODEL, MODEL_HISTORY, OBSERVER, timestamp
from protocols.schema import ProtocolError

DB_ENV = "ASSIST_DB"
DEMO_COLUMNS = (
    "time",
    "position",
    "orientation",
    "user_twist",
    "command_twist",
    "posterior",
    "alpha",
)
OPTIONAL_DEMO_COLUMNS = ("joints", "aperture")  # demos recorded before they were kept lack them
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
migrations = Migrations("assist")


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


@migrations()
def m001_initial(db: Database) -> None:
    db["users"].create({"name": str, "created_at": str}, pk="name")
    db["sessions"].create(
        {
            "user": str,
            "session": str,
            "seed": int,
            "difficulty": str,
            "arbitration": str,
            "clock": str,
            "started_at": str,
            "ended_at": str,
        },
        pk=("user", "session"),
        foreign_keys=[("user", "users", "name")],
    )
    db["demos"].create(
        {
            "id": int,
            "user": str,
            "session": str,
            "episode": int,
            "outcome": str,
            "at_goal": int,
            "ticks": int,
            "dt": float,
            "arbitration": str,
            "clock": str,
            "goals": str,
            "shapes": str,
            "data": bytes,
            "created_at": str,
        },
        pk="id",
        foreign_keys=[("user", "users", "name")],
    )
    db["demos"].create_index(["user", "session", "episode"], unique=True)
    db["models"].create(
        {
            "user": str,
            "kind": str,
            "version": int,
            "params": str,
            "metrics": str,
            "created_at": str,
        },
        pk=("user", "kind", "version"),
        foreign_keys=[("user", "users", "name")],
    )
    db["current_models"].create({"user": str, "kind": str, "version": int}, pk=("user", "kind"))


@migrations()
def m002_demo_weight(db: Database) -> None:
    """Learning while assisting: each demo gets the weight the learner gave it (1 kept,
    0 rejected, between: down-weighted) and why."""
    db["demos"].add_column("weight", float, not_null_default=1.0)
    db["demos"].add_column("weight_reason", str, not_null_default="")


@migrations()
def m003_demo_scene(db: Database) -> None:
    """A demo carries its scene (goals and grasps) and the model version it was made
    under, so it can be learned from and evaluated offline."""
    db["demos"].add_column("scene", str)
    db["demos"].add_column("model_version", int)


@migrations()
def m004_session_records(db: Database) -> None:
    """A session's record as the assist service reports it (assist.session.record/1): its
    P policy, its scene, how it ended and how many episodes it had."""
    for name, kind in (("policy", str), ("scene", str), ("outcome", str), ("episodes", int)):
        db["sessions"].add_column(name, kind)


@migrations()
def m005_demo_ids(db: Database) -> None:
    """Demos delivered exactly once: each has the id its sender gave it, stored once (NULL
    for the demos stored before ids; a unique index allows many NULLs)."""
    db["demos"].add_column("demo_id", str)
    db["demos"].create_index(["demo_id"], unique=True)


@migrations()
def m006_every_demo_kept(db: Database) -> None:
    """A session name used again (after its session ended) made its episodes' demos replace
    the earlier ones: the demo id, not the episode, is what is stored once now."""
    db.execute("DROP INDEX IF EXISTS idx_demos_user_session_episode")
    db["demos"].create_index(["user", "session", "episode"])


@migrations()
def m007_guesses(db: Database) -> None:
    """The legibility learner's guesses: what was shown (the query, the cues at its stop,
    which the user's observer model is rebuilt from), the answer, and the model version it
    made."""
    db["guesses"].create(
        {
            "id": int,
            "user": str,
            "session": str,
            "query_index": int,
            "query": str,
            "features": str,
            "answer": int,
            "confidence": float,
            "pressed_at": float,
            "model_version": int,
            "created_at": str,
        },
        pk="id",
        foreign_keys=[("user", "users", "name")],
    )
    db["guesses"].create_index(["user", "session", "query_index"], unique=True)


@migrations()
def m008_feedback(db: Database) -> None:
    """The feedback each episode got (assist.feedback/1): stored with its demo, in the same
    transaction; its scores as columns, for a user's record."""
    db["feedback"].create(
        {
            "id": int,
            "user": str,
            "session": str,
            "episode": int,
            "demo": int,
            "demo_id": str,
            "settled_at": float,
            "reference_settled_at": float,
            "tip_kind": str,
            "body": str,
            "created_at": str,
        },
        pk="id",
        foreign_keys=[("user", "users", "name"), ("demo", "demos", "id")],
    )
    db["feedback"].create_index(["user", "id"])


@migrations()
def m009_record_links(db: Database) -> None:
    """Records that link to each other, for offline evaluation (`assist eval`):
    - each goal model version to the demo it was learned from (`models.demo`; versions
      stored before it get the user's newest demo stored by the time they were made);
    - each session record is one session even when its name is used again (the key gains
      `started_at`: a reused name replaced the earlier session's record);
    - each demo to its session's record (`demos.session_started_at`; older demos get the
      newest record of their session name started before them)."""
    db["models"].add_column("demo", int)
    db.execute(
        """UPDATE models SET demo = (
               SELECT MAX(d.id) FROM demos d
               WHERE d.user = models.user AND d.created_at <= models.created_at)
           WHERE kind = ?""",
        [GOAL_WEIGHTS],
    )
    db["sessions"].transform(pk=("user", "session", "started_at"))
    db["demos"].add_column("session_started_at", str)
    db.execute(
        """UPDATE demos SET session_started_at = (
               SELECT MAX(s.started_at) FROM sessions s
               WHERE s.user = demos.user AND s.session = demos.session
                 AND s.started_at <= demos.created_at)"""
    )


def _lock_name(path: Path, kind: str) -> str:
    return f"{path}-{kind}.lock"


def _locked_sidecar(path: Path, kind: str, blocking: bool) -> int:
    """A lock file next to the store, flocked (a descriptor of it, not inherited by
    children); BlockingIOError if another holds it and not `blocking`. The file exists only
    while held (`_drop_sidecar` removes it), so a holder that finds the name unlinked or
    made anew after it waited tries again on the file now there."""
    name = _lock_name(path, kind)
    while True:
        fd = os.open(name, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | (0 if blocking else fcntl.LOCK_NB))
            if os.fstat(fd).st_ino == os.stat(name).st_ino:
                return fd
        except FileNotFoundError:
            pass  # removed by its last holder between our flock and the check
        except BaseException:
            os.close(fd)
            raise
        os.close(fd)


def _drop_sidecar(path: Path, kind: str, fd: int) -> None:
    """Remove the lock file while still holding it, then let go."""
    with contextlib.suppress(FileNotFoundError):
        os.unlink(_lock_name(path, kind))
    os.close(fd)


WRITER_ROLES = ("goal-learner", "legibility")  # one writer of each per store


def _take_writer_lock(path: Path, role: str) -> int:
    """The store's writer lock for a role, with our pid and host in it; StoreLocked naming
    the holder if another process (or another Store here) has it. The roles write tables
    of their own (the goal-learner demos and goal models, the legibility service guesses
    and observer models); SQLite serialises their transactions."""
    if role not in WRITER_ROLES:
        raise ValueError(f"unknown writer role {role!r}; choose one of {', '.join(WRITER_ROLES)}")
    try:
        fd = _locked_sidecar(path, _writer_kind(role), blocking=False)
    except BlockingIOError:
        raise StoreLocked(f"{path} is already written by {_holder(path, role)}") from None
    os.ftruncate(fd, 0)
    os.pwrite(fd, f"pid {os.getpid()} on host {socket.gethostname()}".encode(), 0)
    return fd


def _writer_kind(role: str) -> str:
    return "writer" if role == WRITER_ROLES[0] else f"writer-{role}"


def _holder(path: Path, role: str, tries: int = 25) -> str:
    """Who holds the writer lock, as it wrote it (it writes just after taking the lock, so
    an empty file is read again for up to half a second)."""
    for _ in range(tries):
        with contextlib.suppress(FileNotFoundError):
            text = Path(_lock_name(path, _writer_kind(role))).read_text(errors="replace")
            if text.strip():
                return text.strip()
        time.sleep(0.02)
    return "another process (it has not written its pid)"


@contextlib.contextmanager
def _schema_lock(path: Path):
    """One process at a time makes or upgrades the schema (a blocking flock, held for
    milliseconds)."""
    fd = _locked_sidecar(path, "schema", blocking=True)
    try:
        yield
    finally:
        _drop_sidecar(path, "schema", fd)


def _columns_of(demo: dict) -> tuple[str, ...]:
    """The columns a demo has: every required one, and the optional ones it carries."""
    return DEMO_COLUMNS + tuple(n for n in OPTIONAL_DEMO_COLUMNS if demo.get(n) is not None)


def _encode(demo: dict) -> tuple[dict, bytes]:
    """The demo's columns as one zlib blob of float64s, with each column's shape."""
    shapes, chunks = {}, []
    for name in _columns_of(demo):
        values = np.asarray(demo[name], dtype="<f8")
        if values.size and not np.all(np.isfinite(values)):
            raise StoreError(f"demo column {name!r} has NaN or infinite values")
        shapes[name] = list(values.shape)
        chunks.append(values.tobytes())
    return shapes, zlib.compress(b"".join(chunks), 1)  # level 6: 2.5x the time, 2% smaller


def _model_texts(params: dict, metrics: dict) -> tuple[str, str]:
    """A model's params and metrics as stored: strict JSON (NaN refused with ValueError)."""
    return json.dumps(params, allow_nan=False), json.dumps(metrics, allow_nan=False)


def _decode(shapes: dict, data: bytes, arrays: bool = False) -> dict:
    """The columns of a stored demo: lists (as on the wire), or with `arrays` read-only
    numpy arrays (no copy: what offline evaluation reads by the hundred)."""
    raw = zlib.decompress(data)
    out, offset = {}, 0
    for name in (*DEMO_COLUMNS, *OPTIONAL_DEMO_COLUMNS):
        if name not in shapes:  # a demo stored before the column was kept
            out[name] = None
            continue
        shape = shapes[name]
        count = math.prod(shape)
        values = np.frombuffer(raw, dtype="<f8", count=count, offset=offset).reshape(shape)
        offset += 8 * count
        out[name] = values if arrays else values.tolist()
    return out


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
                self._writer_lock = _take_writer_lock(self.path, role)
        try:
            with contextlib.nullcontext() if memory else _schema_lock(self.path):
                self.db = Database(None if memory else self.path, memory=memory)
                try:
                    self.db.execute("PRAGMA journal_mode=WAL")
                    self.db.execute("PRAGMA synchronous=NORMAL")
                    self.db.execute("PRAGMA busy_timeout=5000")
                    self.db.execute("PRAGMA foreign_keys=ON")
                    migrations.apply(self.db)
                except sqlite3.DatabaseError as exc:  # not a store, or one we cannot upgrade
                    self.db.close()
                    raise StoreError(f"cannot open {self.path} as a store: {exc}") from None
                except BaseException:
                    self.db.close()
                    raise
        except BaseException:
            self._release()
            raise

    def close(self) -> None:
        self.db.close()
        self._release()

    def _release(self) -> None:
        """Give up the writer lock, its file removed (a stale pid would mislead)."""
        if self._writer_lock is not None:
            _drop_sidecar(self.path, _writer_kind(self._role), self._writer_lock)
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
        return [row["name"] for row in self.db["users"].rows_where(order_by="name")]

    def _known(self, user: str) -> None:
        if not self.db["users"].count_where("name = ?", [user]):
            raise StoreError(f"unknown user {user!r}")

    def record_session(self, record: dict) -> None:
        """A session's record (an `assist.session.record/1` body): made at its start,
        completed at its end."""
        row = {k: record[k] for k in SESSION_COLUMNS}
        row["scene"] = json.dumps(record["scene"])
        with self._transaction() as conn:
            self._ensure_user(conn, record["user"])
            self._insert(conn, "sessions", row, "INSERT OR REPLACE")

    def sessions(self, user: str) -> list[dict]:
        self._known(user)
        rows = self.db["sessions"].rows_where("user = ?", [user], order_by="started_at")
        return [
            {**row, "scene": json.loads(row["scene"]) if row["scene"] else None} for row in rows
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
        for name in _columns_of(demo):
            if len(demo[name]) != demo["ticks"]:
                raise StoreError(
                    f"demo column {name!r} has {len(demo[name])} rows, not {demo['ticks']}"
                )
        shapes, data = _encode(demo)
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
        out["scene"] = json.loads(row["scene"]) if row.get("scene") else None
        out["model_version"] = row.get("model_version")
        if columns:
            out.update(_decode(json.loads(row["shapes"]), row["data"], arrays))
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
        version. `guess`: user, session, query_index, query (dict), features (G x 3 at the
        stop; n x G x 3 for a press when sure: the checkpoints before it, then the press),
        answer (a goal index, or the number of goals for "not sure"), confidence and
        pressed_at (None for a guess at the robot's stop)."""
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


def model_reply(store: Store, user: str, kind: str, what: str) -> bytes:
    """The reply of `<user>/model/current|history` (and `.../observer/...`): the user's
    current version of `kind` (assist.model/1) or all of them (assist.model.history/1);
    `unknown_user` for a user with none."""
    try:
        if what == "current":
            return MODEL.dump(**store.model(user, kind))
        return MODEL_HISTORY.dump(user=user, models=store.history(user, kind))
    except StoreError as exc:
        raise ProtocolError("unknown_user", str(exc)) from None
