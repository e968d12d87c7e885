"""A progress bar on stderr for long work (tqdm), or none."""

from __future__ import annotations

import contextlib
import sys


class _NoProgress:
    def update(self, n: int = 1) -> None:
        pass


@contextlib.contextmanager
def progress_bar(total: int, disabled: bool, unit: str, desc: str):
    if disabled:
        yield _NoProgress()
        return
    from tqdm import tqdm

    bar = tqdm(total=total, unit=unit, desc=desc, file=sys.stderr)
    try:
        yield bar
    finally:
        bar.close()
