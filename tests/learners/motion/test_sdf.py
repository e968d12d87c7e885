import numpy as np
import pytest

from learners.motion.sdf import BoxField


def yaw(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def test_distances_to_a_box_outside_on_and_inside():
    field = BoxField(np.zeros((1, 3)), np.eye(3)[None], np.array([[0.1, 0.2, 0.3]]))
    points = np.array([[0.5, 0, 0], [0.1, 0, 0], [0, 0, 0], [0.4, 0.6, 0], [0.05, 0, 0]])
    d, grad = field.distance(points)
    np.testing.assert_allclose(d, [0.4, 0.0, -0.1, 0.5, -0.05], atol=1e-12)
    np.testing.assert_allclose(grad[0], [1, 0, 0])
    np.testing.assert_allclose(grad[3], [0.6, 0.8, 0], atol=1e-12)


def test_the_gradient_is_the_derivative_of_the_distance(rng):
    field = BoxField(
        np.array([[0.4, 0.0, 0.1], [0.6, 0.2, 0.05]]),
        np.stack([yaw(0.3), yaw(-1.1)]),
        np.array([[0.02, 0.12, 0.1], [0.03, 0.05, 0.05]]),
    )
    points = rng.uniform([0.2, -0.3, -0.1], [0.8, 0.4, 0.4], (500, 3))
    _, grad = field.distance(points)
    step = 1e-6
    numeric = np.stack(
        [
            (field.distance(points + step * e)[0] - field.distance(points - step * e)[0])
            / (2 * step)
            for e in np.eye(3)
        ],
        axis=-1,
    )
    np.testing.assert_allclose(grad, numeric, atol=1e-5)
    np.testing.assert_allclose(np.linalg.norm(grad, axis=1), 1.0, atol=1e-9)


def test_the_union_is_the_nearest_box_and_shapes_are_kept():
    field = BoxField(
        np.array([[0, 0, 0], [1.0, 0, 0]]), np.stack([np.eye(3)] * 2), np.full((2, 3), 0.1)
    )
    d, grad = field.distance(np.array([[[0.6, 0, 0], [0.3, 0, 0]]]))
    assert d.shape == (1, 2) and grad.shape == (1, 2, 3)
    np.testing.assert_allclose(d, [[0.3, 0.2]])
    np.testing.assert_allclose(grad[0, 0], [-1, 0, 0])


def test_bad_boxes_are_refused():
    with pytest.raises(ValueError):
        BoxField(np.zeros((1, 3)), np.eye(3)[None], np.array([[0.1, 0.0, 0.1]]))
    with pytest.raises(ValueError):
        BoxField(np.zeros((2, 3)), np.eye(3)[None], np.full((2, 3), 0.1))
