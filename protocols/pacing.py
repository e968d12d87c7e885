"""The one loop pacer: every loop that keeps a rate of the protocol (the robot's 240 Hz
physics, a person's or a simulated user's 100 Hz inputs, a real-time episode in a window)
keeps it with a `CycleTimer`, against the monotonic clock.

A cycle that starts late is counted (`late`). A loop that falls more than `max_lag_s`
behind skips ahead rather than run a burst of cycles to catch up (`skipped`); a loop that
must not lose cycles (a benchmark counting its inputs) passes `max_lag_s=None`.
"""

from __future__ import annotations

import time

PHYSICS_HZ = 240.0  # the robot's physics: a state's joints lie on this grid of physics time


class CycleTimer:
    def __init__(self, period_s: float, max_lag_s: float | None = 0.05):
        if not period_s > 0:
            raise ValueError(f"a cycle's period must be > 0 s, got {period_s}")
        self.period = float(period_s)
        self.max_lag = max_lag_s
        self.late = 0
        self.skipped = 0
        self.restart()

    def restart(self) -> None:
        """The next cycle is due now."""
        self.due = time.monotonic()

    def remaining(self) -> float:
        """Seconds until the next cycle is due (<= 0: it is due)."""
        return self.due - time.monotonic()

    def advance(self) -> None:
        """The due cycle has run: the next is one period later (or, far behind, one period
        from now)."""
        self.due += self.period
        behind = time.monotonic() - self.due
        if behind > self.period:
            self.late += 1
        if self.max_lag is not None and behind > self.max_lag:
            self.skipped += 1
            self.due = time.monotonic() + self.period

    def wait(self) -> None:
        """Sleep until the next cycle is due, and count it as run."""
        wait = self.remaining()
        if wait > 0:
            time.sleep(wait)
        self.advance()
