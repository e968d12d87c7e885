from bench.training import ARMS, TrainingConfig, jobs, run_user, summarize

TINY = TrainingConfig(users=2, stubborn=1, episodes=3, pretest=1, workers=1)


def test_the_training_bench_prints_the_issues_keys():
    results = [run_user(job) for job in jobs(TINY)]
    assert [r["adaptability"] == 0 for r in results] == [False, False, True]
    for r in results:
        for arm in ARMS:
            assert len(r["arms"][arm]["tc"]) == TINY.episodes
            assert len(r["arms"][arm]["post_tc"]) == TINY.pretest
    stubborn = results[-1]["arms"]
    assert stubborn["with"]["styles"] == stubborn["without"]["styles"] == [1.0] * TINY.episodes
    figures = summarize(results, TINY)
    for arm in ARMS:
        assert arm in figures["episodes_to_halve_tc"]
        assert figures["stubborn"]["tc_change"][arm] is not None
        assert figures["final_time_s"][arm] > 0
    assert {"ratio", "ratio_ci_low"} <= set(figures)
