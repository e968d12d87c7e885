import numpy as np
import pytest

from learners.base.geometry import hand_orientation, integrate_angular_velocity
from learners.intent.features import (
    CLEARANCE_HEIGHT,
    DEFAULT_WEIGHTS,
    FEATURE_NAMES,
    StraightLineCost,
    trajectory_features,
    validate_weights,
)

DOWN = hand_orientation(np.array([0.0, 0.0, -1.0]), np.array([0.0, -1.0, 0.0]))


def test_features_add_up_over_segments(rng):
    positions = np.cumsum(rng.normal(0, 0.02, (60, 3)), axis=0) + np.array([0.4, 0, 0.2])
    quats = [DOWN]
    for _ in range(59):
        quats.append(integrate_angular_velocity(quats[-1], rng.normal(0, 1, 3), 0.01))
    quats = np.array(quats)
    whole = trajectory_features(positions, quats)
    parts = trajectory_features(positions[:25], quats[:25]) + trajectory_features(
        positions[24:], quats[24:]
    )
    np.testing.assert_allclose(whole, parts)


def test_straight_line_closed_form_matches_fine_discretisation():
    start, end = np.array([0.3, 0.1, 0.4]), np.array([0.6, -0.2, 0.02])
    q_end = hand_orientation(np.array([1.0, 0, 0]), np.array([0, 1.0, 0]))
    t = np.linspace(0, 1, 20001)[:, None]
    line = start + t * (end - start)
    from scipy.spatial.transform import Rotation, Slerp

    slerp = Slerp([0, 1], Rotation.from_quat([DOWN, q_end]))
    quats = slerp(t[:, 0]).as_quat()
    fine = trajectory_features(line, quats)
    closed = [  # each feature alone: the cost under a weight of 1 on it
        StraightLineCost(np.eye(len(FEATURE_NAMES))[k], end[None], q_end[None]).costs(
            start[None], DOWN[None]
        )[0, 0]
        for k in range(len(FEATURE_NAMES))
    ]
    np.testing.assert_allclose(closed, fine, rtol=1e-4, atol=1e-6)


def test_default_weights_are_path_length():
    assert FEATURE_NAMES[0] == "length" and DEFAULT_WEIGHTS.tolist() == [1, 0, 0, 0, 0, 0, 0]
    cost = StraightLineCost(DEFAULT_WEIGHTS, np.array([[0.3, 0.4, 0.0]]), DOWN[None, :])
    assert cost.costs(np.zeros((1, 3)), DOWN[None, :])[0, 0] == pytest.approx(0.5)


def test_low_feature_is_zero_above_clearance_and_full_on_table():
    high = trajectory_features(np.array([[0, 0, 0.45], [0.1, 0, 0.45]]), np.array([DOWN, DOWN]))
    low = trajectory_features(np.array([[0, 0, 0.0], [0.1, 0, 0.0]]), np.array([DOWN, DOWN]))
    assert high[4] == 0.0 and low[4] == pytest.approx(0.1)
    assert CLEARANCE_HEIGHT > 0


@pytest.mark.parametrize("bad", [np.ones(3), -np.ones(6), np.array([1, 0, 0, 0, 0, np.nan])])
def test_bad_weights_raise(bad):
    with pytest.raises(ValueError, match="weights"):
        validate_weights(bad)
