"""Progress on stderr for long work: a tqdm bar on a terminal; where stderr is a file or a
pipe (a log, CI), a plain line now and then and one closing line, so that a log holds no
carriage-return redraws and the finished count once."""

from __future__ import annotations

import contextlib
import sys
import time

LINE_EVERY_S = 30.0  # how often a log gets a line while the work goes on


class _NoProgress:
    def update(self, n: int = 1) -> None:
        pass


class _LogProgress:
    """Progress as whole lines: `desc: 12/40 episodes` at most every LINE_EVERY_S, and the
    total with its time once at the end."""

    def __init__(self, total: int, unit: str, desc: str, stream) -> None:
        self.total, self.unit, self.desc, self.stream = total, unit, desc, stream
        self.done = 0
        self.started = self.shown = time.monotonic()

    def update(self, n: int = 1) -> None:
        self.done += n
        now = time.monotonic()
        if now - self.shown >= LINE_EVERY_S and self.done < self.total:
            self.shown = now
            self._line(f"{self.done}/{self.total} {self.unit}s")

    def close(self) -> None:
        elapsed = time.monotonic() - self.started
        self._line(f"{self.done}/{self.total} {self.unit}s in {elapsed:.0f} s")

    def _line(self, text: str) -> None:
        print(f"{self.desc}: {text}", file=self.stream, flush=True)


@contextlib.contextmanager
def progress_bar(total: int, disabled: bool, unit: str, desc: str):
    if disabled:
        yield _NoProgress()
        return
    if sys.stderr.isatty():
        from tqdm import tqdm

        bar = tqdm(total=total, unit=unit, desc=desc, file=sys.stderr)
    else:
        bar = _LogProgress(total, unit, desc, sys.stderr)
    try:
        yield bar
    finally:
        bar.close()
