from bench.arbitration import CONDITIONS, KINDS, MODES, ArbitrationConfig, run_user, summarize

TINY = ArbitrationConfig(users=1, episodes=2, wrong_starts=0.5, held_out=1, workers=1)


def test_the_arbitration_bench_prints_the_issues_keys():
    results = [run_user((0, TINY))]
    sessions = results[0]["sessions"]
    # the same tasks in every mode: each session's episodes are the same cells in order
    cells = [[(e["kind"], e["condition"]) for e in sessions[m]["episodes"]] for m in MODES]
    assert cells[0] == cells[1] == cells[2] and len(cells[0]) == TINY.episodes
    assert {k for k, _ in cells[0]} == set(KINDS)  # easy and hard in turn
    assert sum(c == "wrong" for _, c in cells[0]) == 1  # half of them start wrong
    assert all(
        e["arbitration"] == m for m in ("timid", "aggressive") for e in sessions[m]["episodes"]
    )
    assert all(e["arbitration"].startswith("adaptive:") for e in sessions["adaptive"]["episodes"])
    figures = summarize(results, TINY)
    for kind in KINDS:
        for condition in CONDITIONS:
            for mode in MODES:
                cell = figures["cells"][kind][condition][mode]
                assert {"time_s", "success_rate", "alpha_mean", "rejected"} <= set(cell)
    assert set(figures["total_time_s"]) == set(figures["learned_accuracy"]) == set(MODES)
    for fixed in ("timid", "aggressive"):  # one user: the interval is the ratio itself
        ratio = figures["total_time_ratio"][fixed]
        modes = ("adaptive", fixed)
        totals = [sum(e["time_s"] for e in sessions[m]["episodes"]) for m in modes]
        assert ratio["ratio"] == totals[0] / totals[1] == ratio["ci95"][0] == ratio["ci95"][1]
