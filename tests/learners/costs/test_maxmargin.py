import numpy as np
import pytest
from scipy.optimize import minimize

from learners.costs.maxmargin import MaxMarginLearner


def brute_force(rows, n_features, reg):
    """The same QP with scipy's SLSQP over (w, zeta): an independent solver. `rows` are
    (difference, loss, cost of its slack)."""
    n = len(rows)
    costs = np.array([c for _, _, c in rows])

    def objective(x):
        w, zeta = x[:n_features], x[n_features:]
        return reg / 2 * w @ w + costs @ zeta

    constraints = [
        {
            "type": "ineq",
            "fun": lambda x, k=k, d=d, loss=loss: d @ x[:n_features] + x[n_features + k] - loss,
        }
        for k, (d, loss, _) in enumerate(rows)
    ]
    result = minimize(
        objective,
        np.ones(n_features + n),
        constraints=constraints,
        bounds=[(0, None)] * (n_features + n),
        method="SLSQP",
        options={"ftol": 1e-12, "maxiter": 500},
    )
    assert result.success
    return result.x[:n_features], result.fun


def test_the_qp_agrees_with_an_independent_solver(rng):
    n_features, reg = 3, 0.5
    learner = MaxMarginLearner(n_features, max_demos=4, max_rows=16, regularization=reg)
    rows = []
    for weight in (1.0, 0.5, 1.0):
        f = rng.random(n_features)
        F = rng.random((4, n_features))
        losses = rng.random(4)
        learner.add_demo(f, F, losses, weight=weight)
        rows += [(F[k] - f, losses[k], weight / 4) for k in range(4)]
    w = learner.fit()
    expected_w, expected_objective = brute_force(rows, n_features, reg)
    assert learner.objective == pytest.approx(expected_objective, abs=1e-5)
    np.testing.assert_allclose(w, expected_w, atol=1e-3)


def test_learning_recovers_hidden_weights_on_synthetic_demos(rng):
    hidden = np.array([0.2, 1.0, 0.0, 2.0, 0.5, 0.0])
    learner = MaxMarginLearner(6, max_demos=40, max_rows=400)

    def choice_set():
        return rng.random((12, 6))

    for _ in range(40):
        options = choice_set()
        best = int(np.argmin(options @ hidden))
        others = np.delete(options, best, axis=0)
        losses = 0.5 * np.abs(others - options[best]).sum(axis=1)
        learner.add_demo(options[best], others, losses)
        learner.fit()
    learned = learner.weights
    held_out = [choice_set() for _ in range(300)]
    agree = np.mean([np.argmin(o @ learned) == np.argmin(o @ hidden) for o in held_out])
    default = np.array([1.0, 0, 0, 0, 0, 0])
    baseline = np.mean([np.argmin(o @ default) == np.argmin(o @ hidden) for o in held_out])
    cosine = learned @ hidden / np.linalg.norm(learned) / np.linalg.norm(hidden)
    assert agree >= 0.85 and agree > baseline + 0.4, (agree, baseline)
    assert cosine > 0.9


def test_a_dropped_demo_does_not_count_and_the_pool_stays_bounded(rng):
    learner = MaxMarginLearner(2, max_demos=3, max_rows=5)
    learner.add_demo(np.array([0.0, 1.0]), np.array([[1.0, 0.0]]), np.array([1.0]), weight=0)
    assert np.allclose(learner.fit(), 0.0, atol=1e-3)
    for _ in range(6):
        learner.add_demo(rng.random(2), rng.random((4, 2)), rng.random(4))
        assert len(learner.rows) <= 5
        learner.fit()
    assert {r.slot for r in learner.rows} <= {0, 1, 2}


@pytest.mark.parametrize(
    "demo, candidates, losses, weight",
    [
        ([0.0, np.nan], [[1.0, 0.0]], [1.0], 1.0),
        ([0.0, 1.0], [[1.0, np.inf]], [1.0], 1.0),
        ([0.0, 1.0], [[1.0, 0.0]], [1.0, 2.0], 1.0),
        ([0.0, 1.0, 2.0], [[1.0, 0.0]], [1.0], 1.0),
        ([0.0, 1.0], [[1.0, 0.0]], [1.0], -1.0),
    ],
)
def test_bad_demos_are_refused(demo, candidates, losses, weight):
    learner = MaxMarginLearner(2)
    with pytest.raises(ValueError):
        learner.add_demo(np.array(demo), np.array(candidates), np.array(losses), weight)
    assert learner.demos_seen == 0 and not learner.rows


def test_path_scaled_weights_make_the_demos_cost_their_length(rng):
    learner = MaxMarginLearner(3, max_demos=4, max_rows=16)
    for _ in range(3):
        f = np.array([1.0, 0.2, 0.1]) * rng.uniform(0.5, 1.5)
        candidates = f + rng.uniform(0.1, 0.5, (4, 3))
        learner.add_demo(f, candidates, rng.uniform(0.05, 0.2, 4))
    learner.fit()
    scaled = learner.path_scaled()
    kept = learner.demo_features[:3]
    assert (kept @ scaled).sum() == pytest.approx(kept[:, 0].sum())
    np.testing.assert_allclose(scaled / scaled.sum(), learner.weights / learner.weights.sum())
