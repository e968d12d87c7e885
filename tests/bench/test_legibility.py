import argparse

from bench import legibility


def test_a_short_legibility_bench_reports_every_figure(tmp_path):
    options = argparse.Namespace(
        observers=2,
        queries=3,
        scenes=1,
        seed=0,
        workers=1,
        plot=str(tmp_path / "legibility.png"),
        no_progress=True,
    )
    figures = legibility.main(options)
    for key in ("active", "random"):
        assert 0.0 <= figures[key]["alignment_at_20"] <= 1.0
        assert figures[key]["queries_to_alignment_0_9"] >= 0
    assert figures["heldout_logloss_gap_at_30"] >= 0.0
    assert 0.0 <= figures["misspecified"]["alignment_at_30"] <= 1.0
    assert 0.0 <= figures["no_conflict"]["alignment_at_20"] <= 1.0
    assert figures["select_ms_p50"] > 0
    assert len(figures["curves"]["alignment"]["active"]) == 4
    assert figures["service"]["queries"] == 3 and figures["service"]["roundtrip_ms_p50"] > 0
    assert (tmp_path / "legibility.png").stat().st_size > 0
    assert legibility.report(figures)


def test_queries_to_alignment_counts_from_where_it_stays():
    assert legibility.queries_to([0.8, 0.95, 0.85, 0.92, 0.93], 0.9) == 3
    assert legibility.queries_to([0.95, 0.96], 0.9) == 0
    assert legibility.queries_to([0.95, 0.8], 0.9) is None
