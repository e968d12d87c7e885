import pytest

from bench.arbitration import (
    CONDITIONS,
    FIXED,
    KINDS,
    MODES,
    ArbitrationConfig,
    run_user,
    summarize,
)
from learners.costs.selection import CANDIDATES, START

TINY = ArbitrationConfig(users=1, episodes=2, wrong_starts=0.5, held_out=1, workers=1)


@pytest.mark.slow  # five sessions and a held-out episode: about 30 s on a loaded host
def test_the_arbitration_bench_prints_the_issues_keys():
    results = [run_user((0, TINY))]
    sessions = results[0]["sessions"]
    # the same tasks in every mode: each session's episodes are the same cells in order
    cells = [[(e["kind"], e["condition"]) for e in sessions[m]["episodes"]] for m in MODES]
    assert all(c == cells[0] for c in cells) and len(cells[0]) == TINY.episodes
    assert {k for k, _ in cells[0]} == set(KINDS)  # easy and hard in turn
    assert sum(c == "wrong" for _, c in cells[0]) == 1  # half of them start wrong
    assert all(e["arbitration"] == FIXED[m] for m in FIXED for e in sessions[m]["episodes"])
    assert FIXED["aggressive_yield"] == "aggressive:yield" and FIXED["timid_yield"] == "timid:yield"
    assert all(e["arbitration"].startswith("adaptive:") for e in sessions["adaptive"]["episodes"])
    # served as the goal-learner serves: a new user's first episode has the default predictor
    for session in sessions.values():
        assert session["episodes"][0]["served"] == START and session["served"] in CANDIDATES
    figures = summarize(results, TINY)
    for kind in KINDS:
        for condition in CONDITIONS:
            for mode in MODES:
                cell = figures["cells"][kind][condition][mode]
                assert {"time_s", "success_rate", "alpha_mean", "rejected"} <= set(cell)
    assert set(figures["total_time_s"]) == set(figures["learned_accuracy"]) == set(MODES)
    assert set(figures["served_accuracy"]) == set(MODES)
    assert set(figures["total_time_ratio"]) == set(FIXED)
    totals = figures["total_time_s"]
    assert figures["adaptive_at_most_aggressive"] == (
        totals["adaptive"] <= min(totals["aggressive"], totals["aggressive_yield"])
    )
    for fixed in FIXED:  # one user: the interval is the ratio itself
        ratio = figures["total_time_ratio"][fixed]
        modes = ("adaptive", fixed)
        totals = [sum(e["time_s"] for e in sessions[m]["episodes"]) for m in modes]
        assert ratio["ratio"] == totals[0] / totals[1] == ratio["ci95"][0] == ratio["ci95"][1]
