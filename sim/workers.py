"""Worker processes for work spread over cores (the study, the benchmarks, offline
evaluation): a terminal's Ctrl-C reaches the whole process group, and a worker should then
end at once and quietly, leaving the parent to say it was interrupted (no traceback of each
worker's KeyboardInterrupt)."""

from __future__ import annotations

import os
import signal

INTERRUPTED = 130  # the shell's status for a program ended by SIGINT


def quiet_on_interrupt() -> None:
    """A pool's initializer: SIGINT ends this worker at once, with nothing printed."""
    signal.signal(signal.SIGINT, lambda signum, frame: os._exit(INTERRUPTED))
