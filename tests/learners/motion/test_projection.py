import cvxpy as cp
import numpy as np
import pytest

from learners.motion.projection import ProjectionError, project


def _reference(desired, normals, bounds, lower, upper) -> np.ndarray:
    x = cp.Variable(len(desired))
    constraints = [x >= lower, x <= upper] + ([normals @ x <= bounds] if len(bounds) else [])
    problem = cp.Problem(cp.Minimize(cp.sum_squares(x - desired)), constraints)
    problem.solve(solver="CLARABEL", tol_gap_abs=1e-12, tol_gap_rel=1e-12, tol_feas=1e-12)
    return x.value


def test_the_projection_is_the_nearest_point_that_meets_every_constraint():
    """Against an interior-point solver at tight tolerance, on random problems; half of them
    with two nearly parallel constraints (two points of the hand on one face), where
    projecting onto one half-space after another leaves a residue."""
    rng = np.random.default_rng(3)
    for trial in range(120):
        m = int(rng.integers(0, 10))
        normals = rng.standard_normal((m, 7))
        if m >= 2 and trial % 2:
            normals[1] = normals[0] + 1e-3 * rng.standard_normal(7)
        bounds = np.abs(rng.standard_normal(m)) * rng.integers(0, 2, m)
        desired = 2.0 * rng.standard_normal(7)
        lower, upper = -rng.uniform(0.5, 2.0, 7), rng.uniform(0.5, 2.0, 7)
        x = project(desired, normals, bounds, lower, upper)
        assert np.all(normals @ x <= bounds + 1e-8)
        assert np.all((lower - 1e-12 <= x) & (x <= upper + 1e-12))
        best = _reference(desired, normals, bounds, lower, upper)
        assert np.sum((x - desired) ** 2) <= np.sum((best - desired) ** 2) + 1e-7


def test_a_point_that_meets_the_constraints_is_its_own_projection():
    desired = np.array([0.1, -0.2, 0.0, 0.3, 0.0, 0.0, 0.1])
    normals = np.eye(7)[:2]
    out = project(desired, normals, np.array([0.5, 0.5]), -np.ones(7), np.ones(7))
    np.testing.assert_array_equal(out, desired)


def test_constraints_that_cannot_all_hold_raise():
    normals = np.array([[1.0, 0, 0, 0, 0, 0, 0], [-1.0, 0, 0, 0, 0, 0, 0]])
    with pytest.raises(ProjectionError):
        project(np.zeros(7), normals, np.array([-0.5, -0.5]), -np.ones(7), np.ones(7))
