"""`assist bench ui`'s figures from records (the bench itself drives a browser: docs/ui.md)."""

import pytest

from bench.ui import figures, pressed, report

BARE = {"p50_ms": 1.0, "p99_ms": 2.0, "lost": 0}


def _records():
    stats = [
        {"commands": 4, "accepted_ms": [5.0, 1.0, 1.0, 7.0]},
        {"commands": 2, "accepted_ms": [3.0, 2.0]},
    ]
    driven = [
        {"user": "a", "session": "s", "inputs": 4, "presses": [0, 3]},
        {"user": "b", "session": "t", "inputs": 3, "presses": [0]},  # one input lost
    ]
    return stats, driven


def test_presses_are_read_by_index_only_where_no_input_was_lost():
    stats, driven = _records()
    assert pressed(stats, driven) == [5.0, 7.0]


def test_the_figures_carry_the_issues_keys_and_count_what_was_lost():
    stats, driven = _records()
    out = figures(stats, driven, BARE, None)
    assert {"p50_ms", "p99_ms"} <= out["ui"].keys() and {"p50_ms", "p99_ms"} <= out["bare"].keys()
    assert (out["inputs"], out["lost"], out["pages"], out["fps"]) == (7, 1, 2, 30)
    assert out["ui"]["presses"] == 2 and out["ui"]["press_p50_ms"] == pytest.approx(6.0)
    assert out["ratio_p99"] == pytest.approx(out["ui"]["p99_ms"] / 2.0)
    assert any("9.00 ms" in line for line in report(out))  # the target: 2 x bare p99 + 5


def test_the_report_splits_the_path_at_the_server_and_names_who_used_the_cores():
    stats, driven = _records()
    hops = {
        "inputs": 7,
        "page_to_server": {"p50_ms": 1.5, "p99_ms": 4.0},
        "in_server": {"p50_ms": 0.2, "p99_ms": 0.9},
    }
    out = {**figures(stats, driven, BARE, None), "hops": hops, "cpu_cores": {"robot": 0.4}}
    text = "\n".join(report(out))
    assert "server read: p50 1.50 ms, p99 4.00 ms" in text and "put: p50 0.20 ms" in text
    assert "cores used: robot 0.40" in text
