import numpy as np
import pytest

from learners.base.goals import Goal, Grasp
from learners.base.scene import Box
from learners.costs.candidates import candidate_trajectories, constraint_terms, trajectory_loss
from learners.costs.maxmargin import MaxMarginLearner
from learners.intent.features import FEATURE_NAMES, N_FEATURES, trajectory_features
from learners.intent.routes import shape_names

DOWN = np.array([1.0, 0.0, 0.0, 0.0])  # hand pointing down (x-axis flip), xyzw


def goal_at(x, y, z=0.05) -> Goal:
    return Goal("g", (Grasp(np.array([x, y, z]), DOWN, np.array([0.0, 0.0, -1.0])),))


def test_candidates_reach_every_grasp_and_turn_the_hand():
    goal = goal_at(0.6, 0.2)
    cands = candidate_trajectories(np.array([0.3, 0.0, 0.4]), np.array([0, 0, 0, 1.0]), goal)
    assert len(cands) == len(shape_names(0))
    for _, positions, orientations in cands:
        np.testing.assert_allclose(positions[-1], goal.grasps[0].position)
        assert abs(orientations[-1] @ DOWN) == pytest.approx(1.0)
        assert np.max(np.linalg.norm(np.diff(positions, axis=0), axis=1)) <= 0.0101


def test_routes_through_an_obstacle_are_no_candidates():
    wall = Box("wall", np.array([0.45, 0.0, 0.17]), np.array([0.02, 0.1, 0.17]))
    goal = goal_at(0.6, 0.0)
    start = np.array([0.3, 0.0, 0.3])
    names = {c[0] for c in candidate_trajectories(start, DOWN, goal, (wall,))}
    assert "direct@0" not in names and "axis-xyz@0" not in names
    assert {"over-0.00@0", "wall0-left@0", "wall0-right@0"} <= names


def test_the_loss_is_zero_to_itself_symmetric_and_grows_with_the_detour():
    a = np.linspace([0, 0, 0], [1, 0, 0], 50)
    near = a + np.array([0, 0.01, 0])
    far = a + np.array([0, 0.1, 0])
    assert trajectory_loss(a, a) == pytest.approx(0.0)
    assert trajectory_loss(a, far) == pytest.approx(trajectory_loss(far, a))
    assert trajectory_loss(a, near) < trajectory_loss(a, far)
    assert trajectory_loss(a, a[::7]) == pytest.approx(0.0, abs=1e-9)


def test_demos_that_go_one_axis_at_a_time_teach_a_price_on_diagonal_moves():
    """Demos along the x-then-y-then-z route: straight lines must cost more than they."""
    rng = np.random.default_rng(3)
    learner = MaxMarginLearner(N_FEATURES)
    for _ in range(6):
        goal = goal_at(rng.uniform(0.45, 0.7), rng.uniform(-0.3, 0.3))
        start, quat = np.array([0.3, 0.0, 0.4]), DOWN
        ((_, positions, orientations),) = [
            c for c in candidate_trajectories(start, quat, goal) if c[0] == "axis-xyz@0"
        ]
        f, F, L = constraint_terms(positions, orientations, goal, loss_scale=5.0)
        learner.add_demo(f, F, L)
        learner.fit()
    w = learner.weights
    diagonal = FEATURE_NAMES.index("diagonal")
    assert w[diagonal] > 0.5 * w.max(), w
    direct = next(c for c in candidate_trajectories(start, quat, goal) if c[0] == "direct@0")
    assert w @ trajectory_features(*direct[1:]) > w @ trajectory_features(positions, orientations)


def test_a_demo_of_one_point_is_refused():
    with pytest.raises(ValueError):
        constraint_terms(np.zeros((1, 3)), np.array([[0, 0, 0, 1.0]]), goal_at(0.5, 0.0))
