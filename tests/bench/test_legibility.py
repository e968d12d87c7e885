"""The legibility bench: its figures hold together, and on a tiny seeded config the
directions it measures hold for observers of the model's own family (active queries learn
them faster than random ones; a motion made legible for an observer reads better to it than
the predictable one)."""

import argparse

import numpy as np
import pytest

from bench import legibility
from bench.legibility_outside import split
from bench.legibility_pools import pools_of
from learners.legibility.committee import Committee
from learners.legibility.legible import generate, predictable
from learners.legibility.observer import Theta
from learners.legibility.queries import build_pool
from sim.observers import draw_observers

SCENE = 0  # the legibility scene of seed 0, as the bench's first one


@pytest.mark.slow
def test_a_short_legibility_bench_reports_every_figure(tmp_path):
    options = argparse.Namespace(
        observers=2,
        queries=3,
        scenes=1,
        seed=0,
        workers=1,
        outside=1,
        outside_model="committee",
        outside_prior="population",
        outside_rule="epig",
        outside_generation=0,
        plot=str(tmp_path / "legibility.png"),
        no_progress=True,
    )
    figures = legibility.main(options)
    curves = figures["curves"]["alignment"]
    for name in ("active", "random", "misspecified", "congruent", "no_distractor"):
        assert len(curves[name]) == 4, name  # the prior, then after each of the 3 queries
    # the same observers start from the same prior, whichever way the queries are chosen
    assert curves["active"][0] == curves["random"][0] == curves["congruent"][0]
    for name in ("active", "random", "congruent"):  # the figures are read off the curves
        assert (
            figures[name]["alignment_at_20"] == curves[name][3] == figures[name]["alignment"]["3"]
        )
    assert figures["misspecified"]["alignment_at_30"] == curves["misspecified"][3]
    assert figures["select_ms_p50"] > 0
    assert figures["service"]["queries"] == figures["service"]["model_version"] == 3
    assert figures["service"]["roundtrip_ms_p50"] > 0
    assert (tmp_path / "legibility.png").stat().st_size > 0
    outside = figures["outside"]  # one observer of each family outside the model's
    assert outside["observers"] == len(outside["families"]) == 7
    assert {"gap_closed_at_0", "own_entropy", "logloss"} <= outside.keys()
    assert outside["config"]["model"] == "committee" and outside["config"]["rule"] == "epig"
    assert outside["flat"]["observers"] == 7  # the flat prior's figures beside
    assert any("outside the family" in line for line in legibility.report(figures))


@pytest.mark.slow
def test_active_queries_learn_an_in_family_observer_faster_than_random_ones():
    """Four observers of the model's family, three queries each: the active belief is
    nearer each one's cue weights on average, and predicts each one's answers on the
    motions held out better than the prior did and, on average, than the random one."""
    layout, _, paths = pools_of(SCENE)
    aligned, gaps = {"active": [], "random": []}, {"prior": [], "active": [], "random": []}
    for seed, observer in enumerate(draw_observers(4, seed=0, kind="model")):
        pool, held = split(build_pool(layout, paths), np.random.default_rng(seed))
        prior = Committee.from_prior(seed)
        gaps["prior"].append(legibility._heldout_gap(observer, layout, prior, held))
        for name, active in (("active", True), ("random", False)):
            curve, session = legibility._run(observer, layout, pool, 3, active, seed)
            aligned[name].append(curve[-1])
            gaps[name].append(legibility._heldout_gap(observer, layout, session.belief, held))
    assert np.mean(aligned["active"]) > np.mean(aligned["random"])
    assert all(a < p for a, p in zip(gaps["active"], gaps["prior"], strict=True)), gaps
    assert np.mean(gaps["active"]) < np.mean(gaps["random"])


@pytest.mark.slow
def test_a_motion_made_legible_for_an_observer_reads_better_to_it_than_the_predictable_one():
    """An observer of the model's family, every goal of the scene: P(its answer is right)
    at 40% of the motion is higher for the motion made legible under its own parameters."""
    layout, fields, _ = pools_of(SCENE)
    observer = draw_observers(1, seed=0, kind="model")[0]
    theta = Theta(observer.weights, np.float64(observer.beta), np.float64(observer.threshold))
    for goal in range(len(layout.goals)):
        legible = generate(layout, goal, theta, fields[goal]).snippet
        p_legible = legibility._p_correct_curve(observer, layout, legible, goal)
        p_predictable = legibility._p_correct_curve(
            observer, layout, predictable(layout, goal), goal
        )
        at = round(legibility.STOP_FOR_GENERATION * (len(p_legible) - 1))
        assert p_legible[at] > p_predictable[at], goal


def test_queries_to_alignment_counts_from_where_it_stays():
    assert legibility.queries_to([0.8, 0.95, 0.85, 0.92, 0.93], 0.9) == 3
    assert legibility.queries_to([0.95, 0.96], 0.9) == 0
    assert legibility.queries_to([0.95, 0.8], 0.9) is None
