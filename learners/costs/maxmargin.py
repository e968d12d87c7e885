"""Online max-margin planning (Ratliff, Bagnell & Zinkevich 2006) for a user's cost weights.

After each demonstration xi_i to goal G_i, with features f_i and candidate trajectories xi to
the same goal with features F and loss L(xi_i, xi):

    minimise   lambda/2 ||w - w0||^2 + sum_i c_i / n_i sum_k zeta_ik
    subject to w . (F_k - f_i) + zeta_ik >= L_k  for every candidate k kept for demo i
               w >= 0, zeta >= 0

c_i is the demo's weight (1 kept, 0 dropped, between: down-weighted), n_i its number of
kept candidates, w0 a prior (0, or the default weights: with few demos, stay near them).
Each candidate has its own slack (the sum of hinge losses, not the max): with one slack per
demo, a candidate that no weights can separate (another route with the
same features and a positive loss) would fix the slack by itself, and the optimum would
give up on every other candidate, w -> 0.

The problem is built once with cvxpy Parameters (DPP) for a bounded number of constraint
rows, and re-solved after each demo; rows not in use are void (zero row, bound -1e3).
Demos live in a ring of slots (the oldest gives way); rows are cutting planes: when the
pool is full, the rows least violated under the current weights go first.
"""

from __future__ import annotations

from dataclasses import dataclass

import cvxpy as cp
import numpy as np

VOID_BOUND = -1e3


@dataclass
class _Row:
    slot: int
    difference: np.ndarray  # F - f_i
    loss: float


class MaxMarginLearner:
    """Cost weights learned online from demonstrations, one convex re-solve per demo."""

    def __init__(
        self,
        n_features: int,
        max_demos: int = 32,
        max_rows: int = 128,
        regularization: float = 1.0,
        prior: np.ndarray | None = None,
    ):
        if n_features < 1 or max_demos < 1 or max_rows < 1 or regularization <= 0:
            raise ValueError("n_features, max_demos and max_rows >= 1; regularization > 0")
        center = np.zeros(n_features) if prior is None else np.asarray(prior, dtype=float)
        if center.shape != (n_features,) or not np.all(np.isfinite(center)):
            raise ValueError(f"the prior needs {n_features} finite weights")
        self.n_features, self.max_demos, self.max_rows = n_features, max_demos, max_rows
        self.w = cp.Variable(n_features, nonneg=True)
        self.zeta = cp.Variable(max_rows, nonneg=True)
        self._A = cp.Parameter((max_rows, n_features))
        self._b = cp.Parameter(max_rows)
        self._c = cp.Parameter(max_rows, nonneg=True)
        objective = regularization / 2 * cp.sum_squares(self.w - center) + self._c @ self.zeta
        self.problem = cp.Problem(cp.Minimize(objective), [self._A @ self.w + self.zeta >= self._b])
        if not self.problem.is_dpp():  # a guard on the formulation, not on input
            raise AssertionError("the max-margin problem must be DPP")
        self.rows: list[_Row] = []
        self.demo_weights = np.zeros(max_demos)
        self.demo_features = np.zeros((max_demos, n_features))
        self._next_slot = 0
        self.demos_seen = 0
        self.weights = np.zeros(n_features)

    def add_demo(
        self,
        demo_features: np.ndarray,
        candidate_features: np.ndarray,
        losses: np.ndarray,
        weight: float = 1.0,
    ) -> None:
        """A demonstration's features, its candidates' (m, d) features and losses (m,)."""
        f = np.asarray(demo_features, dtype=float)
        F = np.atleast_2d(np.asarray(candidate_features, dtype=float))
        L = np.asarray(losses, dtype=float)
        if f.shape != (self.n_features,) or F.shape[1:] != (self.n_features,):
            raise ValueError(f"features must have {self.n_features} entries")
        if len(F) != len(L) or len(F) == 0:
            raise ValueError("one loss per candidate, and at least one candidate")
        finite = np.all(np.isfinite(f)) and np.all(np.isfinite(F)) and np.all(np.isfinite(L))
        if not finite or not np.isfinite(weight) or weight < 0:
            raise ValueError("features, losses and the weight must be finite (weight >= 0)")
        slot = self._next_slot
        self._next_slot = (slot + 1) % self.max_demos
        self.rows = [r for r in self.rows if r.slot != slot]  # the oldest demo gives way
        self.demo_weights[slot] = weight
        self.demo_features[slot] = f
        if weight > 0:  # a dropped demo adds no rows (its slack would cost nothing)
            self.rows += [_Row(slot, F[k] - f, float(L[k])) for k in range(len(F))]
        if len(self.rows) > self.max_rows:
            violation = np.array([r.loss - r.difference @ self.weights for r in self.rows])
            keep = np.sort(np.argsort(-violation, kind="stable")[: self.max_rows])
            self.rows = [self.rows[k] for k in keep]
        self.demos_seen += 1

    def fit(self) -> np.ndarray:
        """Re-solve with the current rows; returns (and keeps) the weights."""
        A = np.zeros((self.max_rows, self.n_features))
        b = np.full(self.max_rows, VOID_BOUND)
        c = np.ones(self.max_rows)  # a void row's slack still costs, so the optimum is unique
        per_slot = np.bincount([r.slot for r in self.rows], minlength=self.max_demos)
        for k, row in enumerate(self.rows):
            A[k], b[k] = row.difference, row.loss
            c[k] = self.demo_weights[row.slot] / per_slot[row.slot]
        self._A.value, self._b.value, self._c.value = A, b, c
        self.problem.solve(solver=cp.CLARABEL)
        if self.problem.status not in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE):
            raise RuntimeError(f"max-margin solve ended {self.problem.status}")
        self.weights = np.maximum(np.asarray(self.w.value, dtype=float), 0.0)
        return self.weights

    @property
    def objective(self) -> float:
        return float(self.problem.value)

    def path_scaled(self, length_feature: int = 0) -> np.ndarray:
        """The weights scaled so that the kept demos cost, together, what their paths are
        long (in metres). The margin fixes the scale of w, not the user: the predictor's
        beta was chosen for costs in metres (the default weights are path length), and
        this keeps a learned model as confident as the default one for the same evidence."""
        kept = self.demo_weights > 0
        cost = float(self.demo_weights[kept] @ (self.demo_features[kept] @ self.weights))
        length = float(self.demo_weights[kept] @ self.demo_features[kept, length_feature])
        if cost <= 1e-9 or length <= 0:
            return self.weights.copy()
        return self.weights * (length / cost)
