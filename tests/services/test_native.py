"""The C libraries' settings a numpy-bound service runs under (services/native.py)."""

import platform

import numpy as np
import pytest
from threadpoolctl import threadpool_info

from services.native import keep_freed_memory, numpy_for_threads


def _blas_threads() -> set[int]:
    return {pool["num_threads"] for pool in threadpool_info() if pool["user_api"] == "blas"}


def test_blas_runs_on_one_thread_inside_the_block_and_as_before_after():
    np.ones((4, 4)) @ np.ones((4, 4))  # BLAS loaded
    before = _blas_threads()
    with numpy_for_threads():
        assert _blas_threads() == {1}
    assert _blas_threads() == before


@pytest.mark.skipif(platform.libc_ver()[0] != "glibc", reason="mallopt is glibc's")
def test_glibc_takes_the_heaps_thresholds():
    assert keep_freed_memory()
