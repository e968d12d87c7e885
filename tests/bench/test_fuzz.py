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
    assert figures["unknown_error_codes"] == []  # every refusal with a documented code
    pages = figures["pages"]  # the pages' server took its share, and still answers
    assert pages["frames"] > 0 and pages["answered"] > 0 and pages["alive_after"]
    assert figures["storm"]["n"] >= figures["during"]["n"]  # the burst is a part of the storm
    for phase in ("before", "during", "storm", "after"):
        assert figures[phase]["n"] > 0 and figures[phase]["p99_ms"] > 0


def test_store_changes_see_a_row_added_or_changed_but_not_the_clean_users_own(tmp_path):
    import sqlite3

    path = tmp_path / "s.db"
    db = sqlite3.connect(path)
    db.execute("CREATE TABLE demos (user TEXT, session TEXT, ticks INT)")
    db.execute("CREATE TABLE models (user TEXT, version INT)")
    db.execute("INSERT INTO demos VALUES ('fuzz0', 's0', 5)")
    db.commit()
    before = fuzz._store_rows(path)
    db.execute("INSERT INTO demos VALUES (?, ?, 9)", (fuzz.CLEAN, fuzz.CLEAN_SESSION))
    db.execute("INSERT INTO models VALUES (?, 1)", (fuzz.CLEAN,))
    db.commit()
    assert fuzz._store_rows(path) == before  # the clean user's own session and its models
    db.execute("INSERT INTO demos VALUES (?, 'nosuch', 1)", (fuzz.CLEAN,))  # not its session
    db.execute("UPDATE demos SET ticks = 6 WHERE user = 'fuzz0'")  # changed in place
    db.commit()
    assert len(before ^ fuzz._store_rows(path)) == 3  # one added, one changed (old and new)
    db.close()
