"""Where a bench's CPU went: every process's user and system time over a window, from Linux's
/proc, grouped by what the process is. A latency that grows with load is read beside which
process took the cores meanwhile."""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path

PROC = Path("/proc")
TICKS = os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else 100


def cpu_seconds(pid: int, gone: float | None = None) -> float:
    """A process's CPU time so far (user + system, all its threads), s; for a process
    gone, `gone` if given (a crashed service, counted elsewhere), else OSError."""
    try:
        stat = (PROC / str(pid) / "stat").read_text()
    except OSError:
        if gone is None:
            raise
        return gone
    fields = stat.rsplit(")", 1)[1].split()  # after the name, which may hold spaces
    return (int(fields[11]) + int(fields[12])) / TICKS


def _times() -> dict[int, tuple[float, str]]:
    """pid -> (its CPU seconds so far, its command line), for every process readable now."""
    out = {}
    for entry in PROC.glob("[0-9]*"):
        try:
            spent = cpu_seconds(int(entry.name))
            command = (entry / "cmdline").read_bytes().replace(b"\0", b" ")
            command = command.decode("utf-8", "replace")
        except OSError:  # gone meanwhile, or not ours to read
            continue
        out[int(entry.name)] = (spent, command.strip())
    return out


class CpuWindow:
    """Cores used per group between `start()` and `stop()`: `group(pid, command)` names a
    process's group (None: "other"). A process that started meanwhile counts from zero;
    one that ended meanwhile is not seen (its time is lost, not misplaced)."""

    def __init__(self, group: Callable[[int, str], str | None]):
        self.group = group
        self.begin: dict[int, tuple[float, str]] = {}
        self.began_at = 0.0

    def start(self) -> None:
        self.begin = _times()
        self.began_at = _uptime()

    def stop(self) -> dict[str, float]:
        end, seconds = _times(), max(_uptime() - self.began_at, 1e-9)
        cores: dict[str, float] = {}
        for pid, (spent, command) in end.items():
            before = self.begin.get(pid)
            used = spent - (before[0] if before and before[1] == command else 0.0)
            if used <= 0:
                continue
            name = self.group(pid, command) or "other"
            cores[name] = cores.get(name, 0.0) + used / seconds
        return {name: round(value, 3) for name, value in sorted(cores.items())}


def _uptime() -> float:
    return float((PROC / "uptime").read_text().split()[0])


def available() -> bool:
    return (PROC / "uptime").is_file()
