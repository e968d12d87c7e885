"""The assist service's outbox: demos a goal-learner has not acknowledged yet, and the rows
of the episodes running, in a small SQLite file of the service's own.

A finished episode's demo goes into `pending` before the session hears its episode is over
(`end` answers only then), and stays there until a goal-learner replies that it stored it;
the service re-sends it until then, after its own restart too. The rows of a running episode
are journalled every JOURNAL_TICKS ticks, so that when the service dies mid-episode, the
next one finds them and sends them as a demo marked `cut_short`.

One assist service per outbox file: an exclusive lock (flock on `<file>.lock`) is held for
the outbox's life, and a second opener is refused with the holder's pid.
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import os
import socket
import sqlite3
import threading
import time
import zlib
from array import array
from pathlib import Path

from services.store import default_path as store_path

JOURNAL_TICKS = 50  # at most this many ticks of a running episode die with the service
SCHEMA = """
CREATE TABLE IF NOT EXISTS pending (
    demo_id TEXT PRIMARY KEY, user TEXT, session TEXT, episode INTEGER,
    payload BLOB, created REAL, attempts INTEGER DEFAULT 0, last_error TEXT,
    refused INTEGER DEFAULT 0);
CREATE TABLE IF NOT EXISTS journal (
    demo_id TEXT PRIMARY KEY, header TEXT, widths TEXT, ticks INTEGER DEFAULT 0);
CREATE TABLE IF NOT EXISTS journal_rows (
    demo_id TEXT, first_tick INTEGER, ticks INTEGER, data BLOB,
    PRIMARY KEY (demo_id, first_tick));
"""


class OutboxLocked(RuntimeError):
    """Another assist service holds this outbox."""


def default_path() -> Path:
    """$ASSIST_OUTBOX, else beside the default store (services/store.py)."""
    if os.environ.get("ASSIST_OUTBOX"):
        return Path(os.environ["ASSIST_OUTBOX"])
    return store_path().parent / "outbox.db"


class Outbox:
    """Pending demos and running episodes' journals. Used from one thread at a time (the
    assist service's demo thread writes, its delivery thread reads and deletes: each call
    takes the connection's lock)."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._lock_file = open(f"{self.path}.lock", "a+")  # noqa: SIM115 (held for life)
        try:
            fcntl.flock(self._lock_file, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            self._lock_file.seek(0)
            holder = self._lock_file.read().strip() or "another process"
            self._lock_file.close()
            raise OutboxLocked(f"outbox {self.path} is in use by {holder}") from None
        self._lock_file.truncate(0)
        self._lock_file.write(f"pid {os.getpid()} on host {socket.gethostname()}\n")
        self._lock_file.flush()
        self.db = sqlite3.connect(self.path, check_same_thread=False, isolation_level=None)
        self.db.execute("PRAGMA journal_mode=WAL")
        self.db.execute("PRAGMA synchronous=NORMAL")
        self.db.executescript(SCHEMA)
        self._mutex = threading.Lock()

    def close(self) -> None:
        with self._mutex:
            self.db.close()
        fcntl.flock(self._lock_file, fcntl.LOCK_UN)
        self._lock_file.close()

    @contextlib.contextmanager
    def _write(self):
        with self._mutex:
            self.db.execute("BEGIN IMMEDIATE")
            try:
                yield self.db
            except BaseException:
                self.db.execute("ROLLBACK")
                raise
            self.db.execute("COMMIT")

    # --- finished demos ---------------------------------------------------------------------

    def put(self, demo_id: str, user: str, session: str, episode: int, payload: bytes) -> None:
        """A finished demo, to send until acknowledged (its journal goes in the same write)."""
        with self._write() as db:
            db.execute(
                "INSERT OR REPLACE INTO pending (demo_id, user, session, episode, payload, "
                "created) VALUES (?, ?, ?, ?, ?, ?)",
                [demo_id, user, session, episode, zlib.compress(payload, 1), time.time()],
            )
            db.execute("DELETE FROM journal WHERE demo_id = ?", [demo_id])
            db.execute("DELETE FROM journal_rows WHERE demo_id = ?", [demo_id])

    def pending(self) -> list[dict]:
        """The demos to send, oldest first (refused ones stay, but are not sent again)."""
        with self._mutex:
            rows = self.db.execute(
                "SELECT demo_id, user, session, episode, payload, attempts FROM pending "
                "WHERE refused = 0 ORDER BY created"
            ).fetchall()
        return [
            {
                "demo_id": r[0],
                "user": r[1],
                "session": r[2],
                "episode": r[3],
                "payload": zlib.decompress(r[4]),
                "attempts": r[5],
            }
            for r in rows
        ]

    def delivered(self, demo_id: str) -> None:
        with self._write() as db:
            db.execute("DELETE FROM pending WHERE demo_id = ?", [demo_id])

    def failed(self, demo_id: str, error: str, refused: bool = False) -> None:
        """A try that got no ack: count it; `refused`: the learner will never take it (it
        stays on disk, for a person to look at, but is not sent again)."""
        with self._write() as db:
            db.execute(
                "UPDATE pending SET attempts = attempts + 1, last_error = ?, refused = ? "
                "WHERE demo_id = ?",
                [error[:500], int(refused), demo_id],
            )

    def counts(self) -> dict[str, int]:
        with self._mutex:
            pending, refused = self.db.execute(
                "SELECT COUNT(*) - COALESCE(SUM(refused), 0), COALESCE(SUM(refused), 0) "
                "FROM pending"
            ).fetchone()
            running = self.db.execute("SELECT COUNT(*) FROM journal").fetchone()[0]
        return {"pending": pending, "refused": refused, "journalled": running}

    # --- running episodes -------------------------------------------------------------------

    def journal(self, demo_id: str, header: dict, widths: dict[str, int]) -> None:
        """A new episode: what its demo will say, should it be cut short."""
        with self._write() as db:
            db.execute(
                "INSERT OR REPLACE INTO journal (demo_id, header, widths) VALUES (?, ?, ?)",
                [demo_id, json.dumps(header), json.dumps(widths)],
            )

    def journal_rows(self, demo_id: str, first_tick: int, ticks: int, data: bytes) -> None:
        """Ticks first_tick .. first_tick + ticks - 1 of a running episode: its columns'
        doubles, column after column (the order of the journal's widths)."""
        with self._write() as db:
            db.execute(
                "INSERT OR REPLACE INTO journal_rows VALUES (?, ?, ?, ?)",
                [demo_id, first_tick, ticks, zlib.compress(data, 1)],
            )
            db.execute(
                "UPDATE journal SET ticks = ? WHERE demo_id = ?", [first_tick + ticks, demo_id]
            )

    def drop_journal(self, demo_id: str) -> None:
        """An episode that ended with nothing to send (no tick)."""
        with self._write() as db:
            db.execute("DELETE FROM journal WHERE demo_id = ?", [demo_id])
            db.execute("DELETE FROM journal_rows WHERE demo_id = ?", [demo_id])

    def cut_short(self) -> list[tuple[dict, dict[str, list]]]:
        """The journalled episodes a dead service left: (header, columns) each, their rows
        as far as they were journalled (the header's `ticks` set to match)."""
        with self._mutex:
            journals = self.db.execute("SELECT demo_id, header, widths FROM journal").fetchall()
            out = []
            for demo_id, header_text, widths_text in journals:
                header, widths = json.loads(header_text), json.loads(widths_text)
                chunks = self.db.execute(
                    "SELECT first_tick, ticks, data FROM journal_rows WHERE demo_id = ? "
                    "ORDER BY first_tick",
                    [demo_id],
                ).fetchall()
                out.append((header, _columns(widths, chunks)))
        return out


def journal_bytes(columns: dict[str, array], widths: dict[str, int], first: int, last: int):
    """Ticks first .. last - 1 of a recording's columns as one journal chunk's bytes."""
    return b"".join(
        columns[name][first * width : last * width].tobytes() for name, width in widths.items()
    )


def _columns(widths: dict[str, int], chunks) -> dict[str, list]:
    """The columns of consecutive journal chunks (a gap ends them: later rows would not
    follow on)."""
    flat: dict[str, array] = {name: array("d") for name in widths}
    expected = 0
    for first_tick, ticks, data in chunks:
        if first_tick != expected:
            break
        raw, offset = zlib.decompress(data), 0
        for name, width in widths.items():
            size = 8 * width * ticks
            flat[name].frombytes(raw[offset : offset + size])
            offset += size
        expected += ticks
    out = {}
    for name, width in widths.items():
        values = flat[name].tolist()
        out[name] = (
            values if width == 1 else [values[i : i + width] for i in range(0, len(values), width)]
        )
    return out
