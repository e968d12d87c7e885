"""The store's file locks (services/store.py): lock files beside the store, each a flock,
released when its holder's process dies, and there only while held (its holder removes it
before letting go, so a stale pid cannot mislead).

- `<file>-writer.lock` (the goal-learner) and `<file>-writer-legibility.lock`: one writer of
  each role per store, held for the writer's lifetime, with the holder's pid and host in it
  so that a second writer is told who holds the file. Readers take no such lock.
- `<file>-schema.lock`: held for milliseconds while the schema is made or upgraded, one
  process at a time (two processes opening a new file at once would otherwise race to
  create it, and one would fail with `database is locked`).
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import socket
import time
from pathlib import Path

WRITER_ROLES = ("goal-learner", "legibility")  # one writer of each per store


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


def _writer_kind(role: str) -> str:
    return "writer" if role == WRITER_ROLES[0] else f"writer-{role}"


def take_writer_lock(path: Path, role: str) -> int:
    """The store's writer lock for a role, with our pid and host in it; BlockingIOError if
    another process (or another Store here) has it (`writer_holder` says who). The roles
    write tables of their own (the goal-learner demos and goal models, the legibility
    service guesses and observer models); SQLite serialises their transactions."""
    if role not in WRITER_ROLES:
        raise ValueError(f"unknown writer role {role!r}; choose one of {', '.join(WRITER_ROLES)}")
    fd = _locked_sidecar(path, _writer_kind(role), blocking=False)
    os.ftruncate(fd, 0)
    os.pwrite(fd, f"pid {os.getpid()} on host {socket.gethostname()}".encode(), 0)
    return fd


def release_writer_lock(path: Path, role: str, fd: int) -> None:
    """Give up the writer lock, its file removed."""
    _drop_sidecar(path, _writer_kind(role), fd)


def writer_holder(path: Path, role: str, tries: int = 25) -> str:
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
def schema_lock(path: Path):
    """One process at a time makes or upgrades the schema (a blocking flock, held for
    milliseconds)."""
    fd = _locked_sidecar(path, "schema", blocking=True)
    try:
        yield
    finally:
        _drop_sidecar(path, "schema", fd)
