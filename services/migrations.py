"""The store's schema (services/store.py), made and upgraded by sqlite-utils migrations: one
function a change, applied in order and recorded in the file, so a store of any age opens
at the current schema with its data kept. A migration once released is never edited; a
change is a new one. They are applied under the schema lock (services/locks.py), one
process at a time; the file runs in WAL mode, so readers never block the writer.
"""

from __future__ import annotations

import contextlib
from pathlib import Path

from sqlite_utils import Database
from sqlite_utils.migrations import Migrations

from protocols.messages import GOAL_WEIGHTS
from services.locks import schema_lock

migrations = Migrations("assist")


def open_at_current_schema(path: Path | None) -> Database:
    """The store's file (None: one in memory), its schema made or upgraded to the current
    one; sqlite3.DatabaseError if it cannot be opened as a store (it is closed again)."""
    with contextlib.nullcontext() if path is None else schema_lock(path):
        db = Database(path, memory=path is None)
        try:
            db.execute("PRAGMA journal_mode=WAL")
            db.execute("PRAGMA synchronous=NORMAL")
            db.execute("PRAGMA busy_timeout=5000")
            db.execute("PRAGMA foreign_keys=ON")
            migrations.apply(db)
        except BaseException:
            db.close()
            raise
    return db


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


@migrations()
def m010_camera(db: Database) -> None:
    """Where the person watched from (a browser page's fixed camera), with each session's
    record and each demo; null for those made before, and for clients without a view."""
    db["sessions"].add_column("camera", str)
    db["demos"].add_column("camera", str)


@migrations()
def m011_trial(db: Database) -> None:
    """The study's trial each demo was (its target, and the robot made wrong on purpose);
    null for demos made before, and outside a study."""
    db["demos"].add_column("trial", str)
