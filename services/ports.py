"""Loopback ports for a run of its own (a test, a benchmark, `assist demo`, `assist simulate`)
that no other program can take between choosing them and binding them.

Two rules make that so. The ports lie outside the kernel's ephemeral range
(/proc/sys/net/ipv4/ip_local_port_range), so no outgoing connection on the host is ever
given one; and a run holds an exclusive lock (flock) on its block of ports for as long as it
uses them, so two runs of ours never choose the same block. A port some other program
already listens on is seen under the lock (a bind tried and closed, where nothing can take
the port meanwhile) and its block skipped.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import random
import socket
import tempfile
from pathlib import Path
from typing import IO

BLOCK = 16  # ports per lock: a run's services take consecutive ports of one block
LOWEST = 10000  # below this lie the well-known and registered ports daemons are set to
LOCK_DIR = Path(tempfile.gettempdir()) / f"assist-ports-{os.getuid()}"
EPHEMERAL_FILE = Path("/proc/sys/net/ipv4/ip_local_port_range")
ATTEMPTS = 200


class PortLease:
    """A block of loopback ports held by this process until `release()` (or the with-block
    ends, or the process exits: the kernel drops the lock with the file)."""

    def __init__(self, base: int, count: int, lock: IO) -> None:
        self.base, self.count, self._lock = base, count, lock

    @property
    def ports(self) -> range:
        return range(self.base, self.base + self.count)

    def endpoints(self, host: str = "127.0.0.1") -> list[str]:
        return [f"tcp/{host}:{port}" for port in self.ports]

    def release(self) -> None:
        if not self._lock.closed:
            self._lock.close()  # closing the file drops the flock

    def __enter__(self) -> PortLease:
        return self

    def __exit__(self, *exc) -> None:
        self.release()


def ephemeral_range() -> tuple[int, int]:
    """The ports the kernel hands to outgoing connections (Linux's default if unreadable)."""
    try:
        low, high = (int(p) for p in EPHEMERAL_FILE.read_text().split())
    except (OSError, ValueError):
        return 32768, 60999
    return low, high


def candidate_bases() -> list[int]:
    """Every block start outside the ephemeral range, in a random order (so that runs
    started together rarely try the same block first)."""
    low, high = ephemeral_range()
    bases = [*range(LOWEST, low - BLOCK + 1, BLOCK), *range(high + 1, 65536 - BLOCK, BLOCK)]
    random.SystemRandom().shuffle(bases)
    return bases


def reserve_ports(count: int = 1) -> PortLease:
    """`count` consecutive loopback ports (at most BLOCK), held until the lease is released."""
    if not 1 <= count <= BLOCK:
        raise ValueError(f"reserve 1 to {BLOCK} ports at once, not {count}")
    LOCK_DIR.mkdir(parents=True, exist_ok=True)
    for base in candidate_bases()[:ATTEMPTS]:
        lock = open(LOCK_DIR / f"{base}.lock", "a")  # noqa: SIM115 (held by the lease)
        try:
            fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            lock.close()
            continue
        if all(not listened_on(port) for port in range(base, base + count)):
            return PortLease(base, count, lock)
        lock.close()
    raise RuntimeError(
        f"no free block of {count} loopback ports outside the ephemeral range after "
        f"{ATTEMPTS} tries (locks in {LOCK_DIR})"
    )


def listened_on(port: int, host: str = "127.0.0.1") -> bool:
    """Whether some program listens on the port (a port left in TIME_WAIT is free to
    listen on again: SO_REUSEADDR, as zenoh binds its listeners)."""
    with socket.socket() as probe:
        probe.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            probe.bind((host, port))
        except OSError:
            return True
    return False


@contextlib.contextmanager
def loopback_endpoint():
    """One held loopback endpoint (`tcp/127.0.0.1:PORT`) for a with-block."""
    with reserve_ports(1) as lease:
        yield lease.endpoints()[0]
