"""The `outside` section of the legibility bench: whole motions are held out, and its figures
are what they say they are."""

import numpy as np
import pytest

from bench.legibility_outside import AT, figures_of, motion_of, split
from bench.legibility_pools import pools_of
from learners.legibility.queries import build_pool


def test_whole_motions_are_held_out_every_stop_of_each():
    layout, _, paths = pools_of(0)
    pool = build_pool(layout, paths)
    asked, held = split(pool, np.random.default_rng(3))
    assert len(asked) + len(held) == len(pool)
    kept, out = {motion_of(q) for q in asked}, {motion_of(q) for q in held}
    assert not kept & out
    assert len(out) == round(len(kept | out) / 3)
    stops = {q.stop for q in pool}
    for motion in out:  # every stop of a held-out motion is held out with it
        assert {q.stop for q in held if motion_of(q) == motion} == stops


def _row(family: str, prior: float, active: float, random: float, own: float) -> dict:
    """An observer's losses: `prior` with no answers, then `active` and `random` at once."""

    def losses(last: float) -> dict:
        return {n: prior if n == 0 else last for n in AT}

    return {
        "family": family,
        "own_entropy": own,
        "active": losses(active),
        "random": losses(random),
    }


def test_the_gap_closed_and_active_minus_random_are_read_off_the_losses():
    rows = [_row("heading", 1.2, 0.8, 1.0, 0.4), _row("heading", 1.0, 0.6, 0.6, 0.2)]
    out = figures_of(rows, queries=30)
    assert out["gap_closed_at_30"] == pytest.approx((1.1 - 0.7) / (1.1 - 0.3))
    assert out["active_minus_random_at_30"] == pytest.approx(-0.1)
    assert out["active_minus_random_at_30_ci_low"] <= -0.1 <= out["active_minus_random_at_30"]
    assert out["active_minus_random_at_30_ci_high"] == pytest.approx(0.0)
    assert out["logloss"]["active"]["0"] == pytest.approx(1.1)


def test_a_population_prior_leaves_the_user_out_and_keeps_a_share_of_the_flat_prior():
    from bench.legibility_outside import OutsideConfig, population_jobs
    from learners.legibility.observer_belief import PARTICLES
    from learners.legibility.population import FLAT_SHARE

    config = OutsideConfig(per_family=1, model="bank")
    rows = []
    for k in range(7):  # one observer per family: user k's posterior, marked by its beta
        posterior = np.zeros((10, 10))
        posterior[:, :8] = 1.0 / 8
        posterior[:, 8] = 100.0 + k
        posterior[:, 9] = 0.5
        rows.append({"posterior": {"bank": posterior}})
    for k, (*_, priors) in enumerate(population_jobs(config, rows)):
        prior = priors["bank"]
        betas = set(np.round(prior.beta[: PARTICLES - round(FLAT_SHARE * PARTICLES)]))
        assert 100.0 + k not in betas and betas <= {100.0 + j for j in range(7)}
        assert len(prior.beta) == PARTICLES and prior.weights.shape == (PARTICLES, 8)
        assert np.allclose(prior.weights.sum(axis=1), 1.0)


@pytest.mark.slow
def test_for_observers_outside_the_models_family_active_choice_is_not_worse_than_random():
    """Small and seeded: two observers of each of three families the learner was not built
    around, in the first scene (its pool is the other tests'), ten queries each, from the
    flat prior. Active queries by the learner's rule
    predict the held-out motions at least as well as random ones, on average."""
    from bench.legibility_outside import OutsideConfig, observer_job, observer_of

    config = OutsideConfig(
        per_family=2, queries=10, scenes=1, model="committee", rule="epig", generation=0
    )
    rows = [
        observer_job((family, index, config))
        for family in ("pointing", "grasp_fit", "nearness")
        for index in range(2)
    ]
    assert all(observer_of(r["family"], 0, config).family == r["family"] for r in rows)
    active = np.mean([r["active"][10] for r in rows])
    random = np.mean([r["random"][10] for r in rows])
    prior = np.mean([r["active"][0] for r in rows])
    assert active < prior and random < prior  # both learn
    assert active <= random, (active, random)


def _goal(learned: float, prior: float, expected_gain: float = 0.1) -> dict:
    return {
        "p_correct_at_0_4": {"predictable": 0.2, "prior_legible": prior, "learned": learned},
        "expected_at_0_4": {"prior_legible": 0.5, "learned": 0.5 + expected_gain},
        "cost_ratio": 1.2,
        "collision_free": True,
        "grasp_point_clear": True,
    }


def test_the_generation_figure_pools_the_observers_whom_the_prior_motion_leaves_unsure():
    from bench.legibility_generation import generation_figures

    rows = [
        [_goal(0.9, 0.6), _goal(0.7, 0.6)],  # reads the prior's motion at 0.6: counted, +0.2
        [_goal(0.95, 0.9)],  # at 0.9: left out of the pooled figure, in the one over all
        [_goal(0.5, 0.7)],  # at 0.7: counted, -0.2
    ]
    out = generation_figures(rows)
    assert out["observers"] == 3 and out["motions"] == 4
    assert out["observers_reading_prior_legible_below_0_8"] == 2
    assert out["learned_minus_prior_legible_at_0_4"] == pytest.approx(0.0)
    assert out["learned_minus_prior_legible_at_0_4_all"] == pytest.approx((0.2 + 0.05 - 0.2) / 3)
    assert out["learned_minus_prior_legible_at_0_4_ci_low"] <= 0.0
    assert out["expected_gain_at_0_4"] == pytest.approx(0.1)
    assert out["max_cost_ratio"] == 1.2 and out["collision_free_rate"] == 1.0
    assert generation_figures([]) == {"observers": 0, "motions": 0}
