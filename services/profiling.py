"""CPU profiles of the services' processes, for whoever chases a cost next (`assist up
--profile DIR`, `assist bench load --profile DIR`).

A sampling profiler outside the process (py-spy), not cProfile: most of a service's work
runs in callbacks on Zenoh's own threads, which Python's profilers never see (they profile
the threads that `threading` started). py-spy samples every thread of a running process
100 times a second, from outside, and writes the samples when the process exits: one file
of collapsed stacks per service (`NAME-PID.txt`, one line per distinct stack with its
count, what flamegraph tools read), and `summary.txt`, each service's busiest functions.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
from collections import Counter
from pathlib import Path

RATE_HZ = 100
WAIT_S = 10.0  # py-spy writes its file once the service has exited
ROOT = Path(__file__).resolve().parents[1]
# the project's packages: py-spy names a frame's file as the interpreter has it, relative
# to where the service started (the checkout) or absolute
PACKAGES = tuple(sorted(p.name for p in ROOT.iterdir() if (p / "__init__.py").exists()))


def own_file(frame: str) -> str | None:
    """The project file of a frame (`function (path:line)`), relative to the checkout; None
    for anything else's (the standard library, site-packages)."""
    path = frame.rpartition(" (")[2].rstrip(")").rpartition(":")[0]
    if path.startswith(str(ROOT) + "/"):
        path = path[len(str(ROOT)) + 1 :]
    return path if path.split("/", 1)[0] in PACKAGES and "/" in path else None


def py_spy() -> str:
    """The py-spy executable: beside this interpreter (the project's venv), else on PATH."""
    here = Path(sys.executable).parent / "py-spy"
    found = str(here) if here.exists() else shutil.which("py-spy")
    if found is None:
        raise FileNotFoundError("profiles need py-spy (bash scripts/setup.sh installs it)")
    return found


def record(pid: int, name: str, folder: Path) -> subprocess.Popen:
    """Sample process `pid` until it exits, into folder/NAME-PID.txt."""
    folder.mkdir(parents=True, exist_ok=True)
    command = [
        py_spy(),
        "record",
        "--pid",
        str(pid),
        "--rate",
        str(RATE_HZ),
        "--format",
        "raw",
        "--nonblocking",  # the service is never paused to be read
        "--output",
        str(folder / f"{name}-{pid}.txt"),
    ]
    return subprocess.Popen(
        command, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE
    )


def finish(recorders: list[subprocess.Popen], folder: Path) -> Path:
    """Wait for the recorders to write their files (their services have exited), then
    summarize them into folder/summary.txt."""
    for recorder in recorders:
        try:
            recorder.wait(WAIT_S)
        except subprocess.TimeoutExpired:
            recorder.terminate()
    out = folder / "summary.txt"
    out.write_text("\n".join(summary(folder)) + "\n")
    return out


def busiest(lines: list[str], top: int = 15) -> tuple[int, list[tuple[str, int]], list]:
    """Samples in all, the functions most often on top of the stack (where the time is
    spent), and the project's own functions most often anywhere on it (what it was spent
    for), from collapsed stacks (`frame;frame;... count`)."""
    total, leaves, ours = 0, Counter(), Counter()
    for line in lines:
        stack, _, count = line.rpartition(" ")
        if not stack or not count.isdigit():
            continue
        samples = int(count)
        total += samples
        frames = stack.split(";")
        leaves[frames[-1]] += samples
        for frame in set(frames):
            if own_file(frame) is not None:
                ours[frame.replace(str(ROOT) + "/", "")] += samples
    return total, leaves.most_common(top), ours.most_common(top)


# What a sample was spent on: the first rule matching a frame, from the top of the stack
# down (a frame's file and function as py-spy names them). A thread whose top frame is
# Thread.run is in native code under it: Zenoh's receive, send and routing on its threads
# (ZENOH_NATIVE).
KINDS = (
    ("decode", ("json/decoder.py", "loads (json/__init__.py", "loads (protocols/schema.py")),
    ("encode", ("json/encoder.py", "dumps (json/__init__.py", "dump (protocols/schema.py")),
    ("validation", ("protocols/schema.py", "protocols/sense.py")),
    ("logging", ("logging/",)),
    ("physics", ("sim/", "pybullet")),
    ("the tick (learners/)", ("learners/",)),
)
ZENOH_NATIVE = "zenoh (native, its threads)"


def kinds(lines: list[str]) -> dict[str, float]:
    """Each kind's share of the samples (`services` for the rest of the services' own code,
    the Zenoh calls it makes included; `other` for what is none of these)."""
    total, counts = 0, Counter()
    for line in lines:
        stack, _, count = line.rpartition(" ")
        if not stack or not count.isdigit():
            continue
        total += int(count)
        frames = stack.split(";")
        counts[_kind(frames)] += int(count)
    return {kind: n / total for kind, n in counts.most_common()} if total else {}


def _kind(frames: list[str]) -> str:
    if frames[-1].startswith("Thread.run (threading.py"):
        return ZENOH_NATIVE
    for frame in reversed(frames):
        for kind, marks in KINDS:
            if any(mark in frame for mark in marks):
                return kind
        if own_file(frame) is not None:
            return "services"
    return "other"


def summary(folder: Path) -> list[str]:
    """Each profile's busiest functions, as text."""
    out: list[str] = []
    for path in sorted(folder.glob("*-*.txt")):
        lines = path.read_text(errors="replace").splitlines()
        total, leaves, ours = busiest(lines)
        out.append(f"== {path.stem}: {total} samples at {RATE_HZ} Hz ({total / RATE_HZ:.1f} s)")
        if not total:
            continue
        out.append("  by kind: " + ", ".join(f"{k} {v:.1%}" for k, v in kinds(lines).items()))
        out.append("  on top of the stack (self):")
        out += [f"    {count / total:6.1%}  {frame}" for frame, count in leaves]
        out.append("  the project's own, anywhere on the stack (inclusive):")
        out += [f"    {count / total:6.1%}  {frame}" for frame, count in ours]
    return out
