import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from learners.assist.policy import approach_target, closest_grasp, straight_line_p
from learners.base.geometry import (
    hand_orientation,
    quat_angle,
    quat_to_matrix,
    rotation_error,
)
from learners.base.goals import Goal, GoalSet, Grasp

DOWN_AXIS = np.array([0.0, 0.0, -1.0])


def test_rotation_error_turns_current_into_target(rng):
    for _ in range(50):
        a, b = rng.normal(size=4), rng.normal(size=4)
        a, b = a / np.linalg.norm(a), b / np.linalg.norm(b)
        expected = (Rotation.from_quat(b) * Rotation.from_quat(a).inv()).as_rotvec()
        np.testing.assert_allclose(rotation_error(a, b), expected, atol=1e-9)


def test_hand_orientation_axes():
    q = hand_orientation(DOWN_AXIS, np.array([1.0, 0.2, 0.0]))
    m = quat_to_matrix(q)
    np.testing.assert_allclose(m[:, 2], DOWN_AXIS, atol=1e-12)
    np.testing.assert_allclose(m[:, 1], np.array([1.0, 0.2, 0.0]) / np.hypot(1.0, 0.2), atol=1e-12)


def test_closest_grasp_prefers_the_aligned_one():
    here = hand_orientation(DOWN_AXIS, np.array([0.0, 1.0, 0.0]))
    turned = hand_orientation(DOWN_AXIS, np.array([1.0, 0.0, 0.0]))
    spot = np.array([0.5, 0.0, 0.1])
    goals = GoalSet([Goal("box", (Grasp(spot, turned, DOWN_AXIS), Grasp(spot, here, DOWN_AXIS)))])
    assert closest_grasp(goals, 0, np.array([0.4, 0, 0.3]), here).orientation is here


def test_prediction_goes_by_the_pregrasp_then_in():
    q = hand_orientation(DOWN_AXIS, np.array([0.0, 1.0, 0.0]))
    grasp = Grasp(np.array([0.5, 0.0, 0.1]), q, DOWN_AXIS)
    beside = np.array([0.3, 0.0, 0.1])
    np.testing.assert_allclose(approach_target(beside, grasp), grasp.pregrasp)
    above = np.array([0.5, 0.0, 0.18])
    np.testing.assert_allclose(approach_target(above, grasp), grasp.position)
    twist = straight_line_p(above, q, grasp)
    assert twist[2] < 0 and np.allclose(twist[:2], 0) and np.allclose(twist[3:], 0)
    assert quat_angle(q, q) == pytest.approx(0.0)
