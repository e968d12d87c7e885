"""`assist bench guessing` in a short form: the figures the issue names, every session
finished, and another user guessing on while a new scene's pool is built."""

import argparse

import pytest

from bench import guessing


@pytest.mark.slow
def test_a_short_run_prints_the_issues_keys_and_guesses_do_not_wait_for_a_build():
    options = argparse.Namespace(
        queries=2, first=2, max_sessions=2, seed=0, instant=False, verbose=False
    )
    figures = guessing.main(options)
    assert figures.keys() >= {"sessions_held", "select_ms_p50", "pool_wait_ms_p99"}
    (point,) = figures["curve"]
    assert point["sessions"] == 2 and point["finished"] == 2 and point["guesses"] == 4
    assert figures["select_ms_p50"] > 0
    # guesses went on while the pool was built (had they waited for it, there would be one)
    assert figures["pool_wait_guesses"] >= 2
