"""`assist bench fuzz` in a short form: hostile messages of every class on every input key
and the pages' websocket, no crash, no hang, nothing stored, and the clean user's session
goes on."""

import argparse

import pytest

from bench import fuzz

KEYS = {
    "messages",
    "by_class",
    "crashes",
    "hangs",
    "store_changes",
    "rss_growth_mb",
    "refused",
    "reply_err",
    "before",
    "during",
    "after",
}


@pytest.mark.slow
def test_a_short_storm_crashes_nothing_hangs_nothing_and_stores_nothing():
    options = argparse.Namespace(messages=1500, burst_rate=500, burst_s=1.0, seed=1, keep=None)
    figures = fuzz.main(options)
    assert figures.keys() >= KEYS
    assert figures["messages"] >= 1500 and set(fuzz.CLASSES) <= figures["by_class"].keys()
    assert (figures["crashes"], figures["hangs"], figures["store_changes"]) == (0, 0, 0)
    assert figures["refused"] > 0 and figures["reply_err"] > 0
    pages = figures["pages"]  # the pages' server took its share, and still answers
    assert pages["frames"] > 0 and pages["answered"] > 0 and pages["alive_after"]
    for phase in ("before", "during", "after"):
        assert figures[phase]["n"] > 0 and figures[phase]["p99_ms"] > 0
