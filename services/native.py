"""How a service whose work is numpy's sets the C libraries under it. Measured on the
legibility service's choices (docs/performance.md), two defaults cost more than half its
throughput on two cores:

- OpenBLAS runs each product on every core. Two choices at once then fight over the
  cores, and its idle threads spin. One BLAS thread each lets CHOOSERS choices run side
  by side.
- glibc hands every array over 128 KiB back to the kernel when it is freed, so each
  choice's 20 MB of temporaries was mapped, zeroed and unmapped again: a tenth of the
  process's CPU was the kernel's. Keeping freed memory for reuse (up to MMAP_BELOW)
  removes that. A process's resident size then stays near its peak, which is what it
  needs anyway.
"""

from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import logging
from collections.abc import Iterator

from threadpoolctl import threadpool_limits

log = logging.getLogger("assist.native")
MMAP_BELOW = 256 * 2**20  # arrays up to this are reused from the heap, not mapped afresh
_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3  # glibc's mallopt parameters (malloc.h)


def keep_freed_memory() -> bool:
    """Ask glibc to reuse freed arrays rather than map them afresh; False where the C
    library is not glibc (nothing changes)."""
    name = ctypes.util.find_library("c")
    try:
        mallopt = ctypes.CDLL(name).mallopt
    except (OSError, AttributeError, TypeError):
        return False
    done = mallopt(_M_MMAP_THRESHOLD, MMAP_BELOW) and mallopt(_M_TRIM_THRESHOLD, 2 * MMAP_BELOW)
    if not done:
        log.warning("mallopt refused the heap's thresholds: freed arrays go back to the kernel")
    return bool(done)


@contextlib.contextmanager
def numpy_for_threads() -> Iterator[None]:
    """BLAS on each caller's own thread alone, and freed memory kept, while the block runs."""
    keep_freed_memory()
    with threadpool_limits(limits=1, user_api="blas"):
        yield
