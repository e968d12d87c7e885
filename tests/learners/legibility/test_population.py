import numpy as np
import pytest

from learners.legibility.committee import MEMBERS, Committee
from learners.legibility.observer_belief import PARTICLES
from learners.legibility.population import (
    DRAWN_PER_USER,
    FLAT_SHARE,
    MAX_ROWS,
    committee_from,
    fit,
    posterior_rows,
    prior_of,
)


def _rows(beta: float) -> dict[str, np.ndarray]:
    """A user's posterior rows, each member's marked by its beta."""
    out = {}
    for name, width in MEMBERS.items():
        rows = np.zeros((DRAWN_PER_USER, width + 2))
        rows[:, :width] = 1.0 / width
        rows[:, width] = beta
        rows[:, width + 1] = 0.5
        out[name] = rows
    return out


def test_a_prior_fitted_on_two_users_holds_their_draws_and_no_one_elses():
    params = fit({"ann": _rows(101.0), "bo": _rows(102.0)}, MEMBERS)
    assert params["users"] == ["ann", "bo"]
    for name, theta in prior_of(params, seed=0).items():
        fitted = PARTICLES - round(FLAT_SHARE * PARTICLES)
        assert set(np.round(theta.beta[:fitted])) == {101.0, 102.0}, name
        assert 103.0 not in set(np.round(theta.beta))
        assert len(theta.beta) == PARTICLES and np.allclose(theta.weights.sum(axis=1), 1.0)
        assert theta.weights.shape[1] == MEMBERS[name]


def test_a_fitted_prior_keeps_every_users_share_alike_within_its_size():
    users = {f"u{k}": _rows(100.0 + k) for k in range(3 * MAX_ROWS // DRAWN_PER_USER)}
    params = fit(users, MEMBERS)
    for name, rows in params["members"].items():
        rows = np.array(rows)
        assert len(rows) <= MAX_ROWS
        counts = np.unique(rows[:, MEMBERS[name]], return_counts=True)[1]
        assert len(counts) == len(users) and counts.min() == counts.max()


def test_rows_of_the_wrong_width_and_no_users_are_refused():
    with pytest.raises(ValueError, match="at least one user"):
        fit({}, MEMBERS)
    bad = _rows(100.0)
    bad["bank"] = bad["bank"][:, :5]
    with pytest.raises(ValueError, match="member 'bank'"):
        fit({"ann": bad}, MEMBERS)


def test_no_fitted_prior_is_the_flat_one_and_a_posterior_is_drawn_per_member():
    flat, also = committee_from(None, 7), Committee.from_prior(7)
    for name in MEMBERS:
        np.testing.assert_array_equal(
            flat.beliefs[name].particles.weights, also.beliefs[name].particles.weights
        )
    rows = posterior_rows(flat, seed=1)
    assert {n: r.shape for n, r in rows.items()} == {
        n: (DRAWN_PER_USER, w + 2) for n, w in MEMBERS.items()
    }
    started = committee_from(fit({"ann": _rows(101.0)}, MEMBERS), 7)
    assert 101.0 in set(np.round(started.beliefs["bank"].particles.beta))
