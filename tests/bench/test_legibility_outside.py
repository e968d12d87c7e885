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
    around, ten queries each, from the flat prior. Active queries by the learner's rule
    predict the held-out motions at least as well as random ones, on average."""
    from bench.legibility_outside import OutsideConfig, observer_job, observer_of

    config = OutsideConfig(per_family=2, queries=10, scenes=2, model="committee", rule="epig")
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
