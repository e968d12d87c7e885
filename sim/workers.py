"""Worker processes for work spread over cores (the study, the benchmarks, offline
evaluation): a terminal's Ctrl-C reaches the whole process group, and the workers should
then end quietly, leaving the parent to stop them and to say it was interrupted (no
traceback of each worker's KeyboardInterrupt)."""

from __future__ import annotations

import multiprocessing
import os
import signal

INTERRUPTED = 130  # the shell's status for a program ended by SIGINT
# Workers are spawned, never forked: a fork copies a process whose threads (torch's pool,
# zenoh's runtime, a test run's earlier work) may hold locks that then never come free in
# the child (seen: a legibility bench's forked worker hung in torch for good).
SPAWN = multiprocessing.get_context("spawn")


def quiet_on_interrupt() -> None:
    """A ProcessPoolExecutor's initializer: SIGINT ends this worker at once, with nothing
    printed (the executor sees a worker gone and lets its parent's shutdown return)."""
    signal.signal(signal.SIGINT, lambda signum, frame: os._exit(INTERRUPTED))


def ignore_interrupt() -> None:
    """A multiprocessing.Pool's initializer: SIGINT is the parent's to handle, which
    terminates the pool. (A Pool worker must not exit on its own there: an idle one holds
    the task queue's lock while it waits, and the parent's terminate() takes that lock.)"""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
