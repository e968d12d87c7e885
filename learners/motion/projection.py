"""The nearest joint velocity to the one asked for that keeps every approach within its
allowance and every joint within its stopping bounds: the Euclidean projection of `desired`
onto the polyhedron {x : a_i . x <= b_i, lower <= x <= upper}.

Projecting onto one half-space after another, a few passes over (what sim/world.py once
did), leaves a residue where two constraints are nearly parallel: two points of the hand
against one face of a wall. Scaled down to hold them, the arm stopped instead of sliding
along the face. This solves the projection exactly, by the dual active-set method of
Goldfarb & Idnani (Math. Programming 27, 1983) for the identity Hessian: from the
unconstrained point, add the most violated constraint, step until it holds or an active
constraint's multiplier reaches zero (that one leaves), and repeat. Each step is a least
squares of at most n active constraints, so with seven joints it is cheap; it ends in
finitely many steps on a feasible problem (x = 0 is feasible for every cut the world makes).
"""

from __future__ import annotations

import numpy as np

TOLERANCE = 1e-9  # a constraint violated by less than this holds (rounding)
MAX_STEPS = 200  # far more than a problem with seven unknowns needs


class ProjectionError(RuntimeError):
    """The constraints could not be met (infeasible, or the steps ran out)."""


def project(
    desired: np.ndarray,
    normals: np.ndarray,
    bounds: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
) -> np.ndarray:
    """argmin |x - desired| subject to normals @ x <= bounds and lower <= x <= upper."""
    n = len(desired)
    eye = np.eye(n)
    rows = np.vstack([np.reshape(normals, (-1, n)), eye, -eye])
    limits = np.concatenate([np.ravel(bounds), upper, -lower])
    x = np.asarray(desired, dtype=float).copy()
    active: list[int] = []
    multipliers = np.zeros(0)
    for _ in range(MAX_STEPS):
        slack = rows @ x - limits
        slack[active] = -np.inf
        p = int(np.argmax(slack))
        if slack[p] <= TOLERANCE:
            return x
        added = 0.0  # the new constraint's multiplier
        while True:
            a = rows[p]
            if active:
                basis = rows[active].T
                r = np.linalg.lstsq(basis, a, rcond=None)[0]
                z = a - basis @ r
            else:
                r, z = np.zeros(0), a
            zz = float(z @ z)
            full = (float(a @ x) - limits[p]) / zz if zz > 1e-12 * float(a @ a) else np.inf
            blocking = [(multipliers[i] / r[i], i) for i in range(len(active)) if r[i] > 1e-12]
            partial, leaving = min(blocking, default=(np.inf, -1))
            step = min(full, partial)
            if not np.isfinite(step):
                raise ProjectionError("the constraints cannot all hold")
            x = x - step * z
            multipliers = multipliers - step * r
            added += step
            if full <= partial:
                active.append(p)
                multipliers = np.append(multipliers, added)
                break
            del active[leaving]
            multipliers = np.delete(multipliers, leaving)
    raise ProjectionError(f"no projection within {MAX_STEPS} steps")
