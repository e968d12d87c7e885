import math

import numpy as np
import pytest
from scipy.special import logsumexp

from bench.tick import synthetic_goals
from learners.base.geometry import hand_orientation, integrate_angular_velocity
from learners.base.goals import Goal, GoalSet, Grasp
from learners.base.scene import Box
from learners.intent.features import DEFAULT_WEIGHTS, N_FEATURES
from learners.intent.prediction import GoalPredictor, batch_log_posterior, log_normalize

DOWN = hand_orientation(np.array([0.0, 0.0, -1.0]), np.array([0.0, -1.0, 0.0]))


def random_walk(rng, steps=300, dt=0.01):
    """An unassisted trajectory: each pose is the last plus the user's input times dt."""
    position, orientation = np.array([0.3, 0.0, 0.3]), DOWN.copy()
    positions, orientations, inputs = [position], [orientation], []
    for _ in range(steps):
        linear = rng.normal(0, 0.1, 3) + np.array([0.05, 0.0, -0.02])
        angular = rng.normal(0, 0.3, 3)
        inputs.append((linear, angular))
        position = position + linear * dt
        orientation = integrate_angular_velocity(orientation, angular, dt)
        positions.append(position)
        orientations.append(orientation)
    return np.array(positions), np.array(orientations), inputs


@pytest.mark.parametrize(
    "weights",
    [
        DEFAULT_WEIGHTS,
        np.array([0.0, 1.0, 1.0, 1.0, 0.0, 0.0, 0.0]),
        np.array([0.5, 0.2, 0.1, 0.8, 0.6, 0.05, 0.7]),
    ],
)
def test_incremental_update_matches_batch_eq2(rng, weights):
    goals = synthetic_goals(rng, objects=6, grasps=3)
    positions, orientations, inputs = random_walk(rng)
    predictor = GoalPredictor(goals, weights, beta=30.0, cap=1.0, forget_rate=0.0, idle_rate=0.0)
    for k, (linear, angular) in enumerate(inputs):
        predictor.update(positions[k], orientations[k], linear, angular, 0.01)
        if k % 50 == 49:
            batch = batch_log_posterior(
                goals, positions[: k + 2], orientations[: k + 2], weights, beta=30.0
            )
            np.testing.assert_allclose(predictor.log_posterior, batch, atol=1e-8)


def test_posterior_is_a_capped_distribution(rng):
    goals = synthetic_goals(rng)
    predictor = GoalPredictor(goals, beta=200.0, cap=0.99)
    positions, orientations, inputs = random_walk(rng, steps=500)
    for k, (linear, angular) in enumerate(inputs):
        posterior = predictor.update(positions[k], orientations[k], linear, angular, 0.01)
        assert np.all(np.isfinite(posterior)) and np.all(posterior > 0)
        assert posterior.sum() == pytest.approx(1.0)
        assert posterior.max() <= 0.99 + 1e-9


def test_no_underflow_at_extreme_beta():
    goal_set = GoalSet(
        [
            Goal(f"g{i}", (Grasp(np.array([0.5, y, 0.1]), DOWN, np.array([0, 0, -1.0])),))
            for i, y in enumerate((-0.3, 0.3))
        ]
    )
    predictor = GoalPredictor(goal_set, beta=1e6, cap=1.0, forget_rate=0.0, idle_rate=0.0)
    posterior = predictor.update(
        np.array([0.3, 0, 0.3]), DOWN, np.array([0, 0.2, 0]), np.zeros(3), 0.01
    )
    assert np.all(np.isfinite(posterior))
    assert posterior[1] == pytest.approx(1.0)


def test_robot_motion_adds_no_evidence(rng):
    """Moving the hand while the user gives no input only relaxes toward the prior."""
    goals = synthetic_goals(rng, objects=4)
    predictor = GoalPredictor(goals, forget_rate=0.0, idle_rate=0.0)
    predictor.update(np.array([0.3, 0, 0.3]), DOWN, np.array([0.1, 0.1, 0]), np.zeros(3), 0.01)
    before = predictor.posterior.copy()
    for x in np.linspace(0.3, 0.7, 20):
        predictor.update(np.array([x, -0.2, 0.1]), DOWN, np.zeros(3), np.zeros(3), 0.01)
    np.testing.assert_allclose(predictor.posterior, before)


def test_idle_decay_moves_toward_prior_and_keeps_argmax(rng):
    goals = synthetic_goals(rng, objects=5)
    predictor = GoalPredictor(goals, idle_rate=1.0)
    here = np.array([0.3, 0.0, 0.3])
    for _ in range(100):
        predictor.update(here, DOWN, np.array([0.1, 0.05, -0.05]), np.zeros(3), 0.01)
    top, peak = int(np.argmax(predictor.posterior)), predictor.posterior.max()
    for _ in range(100):
        predictor.update(here, DOWN, np.zeros(3), np.zeros(3), 0.01)
    assert int(np.argmax(predictor.posterior)) == top
    assert 1 / 5 < predictor.posterior.max() < peak


def test_prediction_follows_a_straight_reach():
    grasps = [
        Goal(name, (Grasp(np.array(p), DOWN, np.array([0, 0, -1.0])),))
        for name, p in (
            ("left", [0.5, 0.3, 0.1]),
            ("mid", [0.6, 0.0, 0.1]),
            ("right", [0.5, -0.3, 0.1]),
        )
    ]
    predictor = GoalPredictor(GoalSet(grasps))
    position = np.array([0.3, 0.0, 0.3])
    direction = np.array([0.5, -0.3, 0.1]) - position
    velocity = 0.1 * direction / np.linalg.norm(direction)
    for _ in range(100):
        predictor.update(position, DOWN, velocity, np.zeros(3), 0.01)
        position = position + velocity * 0.01
    assert int(np.argmax(predictor.posterior)) == 2


def test_log_normalize_matches_scipy(rng):
    values = rng.normal(0, 300, 12)
    np.testing.assert_allclose(log_normalize(values), values - logsumexp(values))


@pytest.mark.parametrize(
    "bad",
    [
        dict(user_linear=np.array([math.nan, 0, 0])),
        dict(user_angular=np.array([0, math.inf, 0])),
        dict(position=np.array([0.3, 0.0])),
        dict(orientation=np.array([0, 0, 0, math.nan])),
        dict(dt=0.0),
    ],
)
def test_bad_input_raises_clear_error_and_keeps_belief(rng, bad):
    predictor = GoalPredictor(synthetic_goals(rng, objects=3))
    before = predictor.log_posterior.copy()
    args = dict(
        position=np.array([0.3, 0, 0.3]),
        orientation=DOWN,
        user_linear=np.zeros(3),
        user_angular=np.zeros(3),
        dt=0.01,
    )
    args.update(bad)
    with pytest.raises(ValueError, match=r"finite|need|dt"):
        predictor.update(**args)
    np.testing.assert_array_equal(predictor.log_posterior, before)


def test_empty_goal_list_and_bad_settings_raise():
    with pytest.raises(ValueError, match="at least one goal"):
        GoalSet([])
    with pytest.raises(ValueError, match="no grasps"):
        GoalSet([Goal("empty", ())])
    goals = GoalSet([Goal("g", (Grasp(np.zeros(3), DOWN, np.array([0, 0, -1.0])),))])
    with pytest.raises(ValueError, match="beta"):
        GoalPredictor(goals, beta=-1.0)
    with pytest.raises(ValueError, match="weights"):
        GoalPredictor(goals, weights=np.ones(N_FEATURES - 1))
    with pytest.raises(ValueError, match="weights"):
        GoalPredictor(goals, weights=-np.ones(N_FEATURES))


def test_certainty_does_not_break_the_cap():
    """Learned weights can be large: a posterior that rounds to exactly 1 is still capped."""
    goal_set = GoalSet(
        [
            Goal(f"g{i}", (Grasp(np.array([0.5, y, 0.1]), DOWN, np.array([0, 0, -1.0])),))
            for i, y in enumerate((-0.3, 0.0, 0.3))
        ]
    )
    predictor = GoalPredictor(goal_set, np.array([100.0, 0, 0, 0, 0, 0, 0]), cap=0.99)
    for _ in range(50):
        posterior = predictor.update(
            np.array([0.5, 0.2, 0.2]), DOWN, np.array([0, 0.25, 0]), np.zeros(3), 0.01
        )
    assert posterior.max() == pytest.approx(0.99) and np.all(posterior > 0)
    assert posterior.sum() == pytest.approx(1.0)


def test_route_cost_to_go_reads_a_detour_past_a_wall():
    """With a wall in the way, moving toward its end is the way to a goal behind it: the
    route-aware predictor gives the goal behind it far more weight than the straight-line
    one, which reads the move as heading for the side goal."""
    wall = Box("wall", np.array([0.45, 0.0, 0.17]), np.array([0.02, 0.12, 0.17]))
    goal_set = GoalSet(
        [
            Goal(name, (Grasp(np.array([0.65, y, 0.05]), DOWN, np.array([0, 0, -1.0])),))
            for name, y in (("behind", 0.0), ("side", 0.45))
        ]
    )
    routes = GoalPredictor(goal_set, obstacles=(wall,))
    lines = GoalPredictor(goal_set)
    position = np.array([0.3, 0.0, 0.25])
    for _ in range(60):  # 0.6 s toward the wall's end (+y), at 0.15 m/s
        velocity = np.array([0.05, 0.14, 0.0])
        routes.update(position, DOWN, velocity, np.zeros(3), 0.01)
        lines.update(position, DOWN, velocity, np.zeros(3), 0.01)
        position = position + velocity * 0.01
    assert lines.posterior[1] > lines.posterior[0]
    assert routes.posterior[0] > 2 * lines.posterior[0]
