"""bench/cpu.py: a busy process's cores over a window are what it spent, in its own group."""

import os
import time

import pytest

from bench.cpu import CpuWindow, available


@pytest.mark.skipif(not available(), reason="no /proc")
def test_a_process_that_spins_is_seen_using_the_cpu_it_spent():
    me = os.getpid()
    window = CpuWindow(lambda pid, command: "me" if pid == me else None)
    wall, spent = time.monotonic(), time.process_time()
    window.start()
    while time.process_time() - spent < 0.4:  # 0.4 s of CPU, however long a shared host takes
        pass
    cores = window.stop()
    expected = (time.process_time() - spent) / (time.monotonic() - wall)
    assert cores["me"] == pytest.approx(expected, abs=0.1)
