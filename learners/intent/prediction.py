"""Goal prediction from the user's input so far (the abstract's eq. 2), updated per tick.

    P(G | xi_{S->U}) ∝ P(G) exp(-beta [C(xi_{S->U}) + C*(U->G) - C*(S->G)])

C(xi_{S->U}) is the same for every goal and cancels when normalising; what is left per goal
telescopes over ticks into the change of its cost-to-go. So each tick adds, for every goal,

    -beta [C*(x + u dt -> G) - C*(x -> G)]

where x is the hand pose now and u the *user's* input: the robot's own share of the motion
adds no evidence, or assistance would become evidence for its own guess (lock-in). A tick
costs O(grasps), whatever the length of the trajectory. On top of the evidence, the belief
forgets slowly toward the prior (faster while the user gives no input), and no goal may hold
more than `cap` of the probability, so a wrong belief can always be argued out of.
"""

from __future__ import annotations

import math

import numpy as np

from learners.base.geometry import integrate_angular_velocity
from learners.base.goals import GoalSet
from learners.intent.features import DEFAULT_WEIGHTS, StraightLineCost, trajectory_features
from learners.intent.routes import RouteCost

DEFAULT_BETA = 40.0


def log_normalize(log_weights: np.ndarray) -> np.ndarray:
    """log_weights minus their log-sum-exp: a stable log of a normalised distribution."""
    top = log_weights.max()
    return log_weights - (top + math.log(float(np.exp(log_weights - top).sum())))


class GoalPredictor:
    """Incremental posterior over a scene's goals from the user's twists."""

    def __init__(
        self,
        goals: GoalSet,
        weights: np.ndarray = DEFAULT_WEIGHTS,
        beta: float = DEFAULT_BETA,
        prior: np.ndarray | None = None,
        cap: float = 0.99,
        forget_rate: float = 0.05,
        idle_rate: float = 0.5,
        idle_speed: float = 0.005,
        obstacles: tuple | None = None,
    ):
        """`obstacles` picks the cost-to-go: None, straight lines to the grasps (cheap; right
        for the default weights in open scenes); a tuple (empty too), the cheapest clear
        route around those obstacles (learners/intent/routes.py), which learned weights need: under
        them the best way to a goal is often not a straight line."""
        if not isinstance(goals, GoalSet):
            goals = GoalSet(goals)
        if not (math.isfinite(beta) and beta > 0):
            raise ValueError(f"beta must be finite and > 0, got {beta}")
        if not (0.0 < cap <= 1.0):
            raise ValueError(f"cap must be in (0, 1], got {cap}")
        if min(forget_rate, idle_rate) < 0:
            raise ValueError("forget_rate and idle_rate must be >= 0")
        n = len(goals)
        if prior is None:
            prior = np.full(n, 1.0 / n)
        prior = np.asarray(prior, dtype=float)
        if prior.shape != (n,) or not np.all(np.isfinite(prior)) or np.any(prior <= 0):
            raise ValueError(f"prior must be {n} positive finite numbers")
        self.goals = goals
        if obstacles is None:
            self.cost = StraightLineCost(weights, goals.positions, goals.quats)
        else:
            self.cost = RouteCost(weights, goals, tuple(obstacles))
        self.beta = float(beta)
        self.log_prior = np.log(prior / prior.sum())
        cap = max(cap, 1.0 / n)  # a lone goal holds everything
        self.log_cap = math.log(cap)
        self.log_rest = math.log1p(-cap) if cap < 1.0 else -math.inf
        self.forget_rate = forget_rate
        self.idle_rate = idle_rate
        self.idle_speed = idle_speed
        self._uses_rotation = self.cost.weights[5] > 0
        self.reset()

    def reset(self) -> None:
        self.log_posterior = self.log_prior.copy()
        self._posterior = np.exp(self.log_posterior)
        self._prior_shares: dict[float, np.ndarray] = {}
        self._poses = np.empty((2, 3))
        self._quats = np.empty((2, 4))

    @property
    def posterior(self) -> np.ndarray:
        """The current belief (a view: copy it to keep it past the next update)."""
        return self._posterior

    def update(
        self,
        position: np.ndarray,
        orientation: np.ndarray,
        user_linear: np.ndarray,
        user_angular: np.ndarray,
        dt: float,
    ) -> np.ndarray:
        """Fold one tick of user input into the belief; returns the posterior."""
        if not (math.isfinite(dt) and dt > 0):
            raise ValueError(f"dt must be finite and > 0, got {dt}")
        poses, quats = self._poses, self._quats
        try:
            poses[0] = position
            np.multiply(user_linear, dt, out=poses[1])
            quats[0] = orientation
            angular = np.asarray(user_angular, dtype=float).reshape(3)
        except ValueError as exc:
            raise ValueError(
                "position, user linear and angular velocity need 3 numbers, orientation 4"
            ) from exc
        moved_sq = float(poses[1] @ poses[1])
        poses[1] += poses[0]
        angular_sq = float(angular @ angular)
        if not math.isfinite(float(poses.sum()) + float(quats[0].sum()) + angular_sq):
            raise ValueError(
                "position, orientation and user input must be finite, got "
                f"position={np.asarray(position).tolist()}, orientation="
                f"{np.asarray(orientation).tolist()}, linear={np.asarray(user_linear).tolist()}, "
                f"angular={angular.tolist()}"
            )
        quats[1] = (
            integrate_angular_velocity(quats[0], angular, dt) if self._uses_rotation else quats[0]
        )
        to_go = self.goals.per_goal_min(self.cost.costs(poses, quats))

        rate = self.forget_rate
        idle = self.idle_speed * dt
        if moved_sq < idle * idle and angular_sq < (10 * self.idle_speed) ** 2:
            rate += self.idle_rate
        keep = math.exp(-rate * dt)
        prior_share = self._prior_shares.get(keep)
        if prior_share is None:
            prior_share = self._prior_shares[keep] = (1.0 - keep) * self.log_prior
        log_post = self.log_posterior - self.beta * (to_go[1] - to_go[0])
        log_post *= keep
        log_post += prior_share
        self.log_posterior = self._capped(log_normalize(log_post))
        self._posterior = np.exp(self.log_posterior)
        return self._posterior

    def _capped(self, log_post: np.ndarray) -> np.ndarray:
        """Scale a normalised log posterior so the top goal holds at most `cap`."""
        top = int(np.argmax(log_post))
        if log_post[top] <= self.log_cap or len(log_post) == 1:
            return log_post
        others = np.delete(log_post, top)
        most = float(others.max())
        if not math.isfinite(most):  # the others underflowed: share the rest evenly
            capped = np.full_like(log_post, self.log_rest - math.log(len(others)))
        else:  # their mass from their own log-sum-exp: 1 - p_top rounds to 0 near certainty
            log_others_mass = most + math.log(float(np.exp(others - most).sum()))
            capped = log_post + (self.log_rest - log_others_mass)
        capped[top] = self.log_cap
        return capped


def batch_log_posterior(
    goals: GoalSet,
    positions: np.ndarray,
    orientations: np.ndarray,
    weights: np.ndarray = DEFAULT_WEIGHTS,
    beta: float = DEFAULT_BETA,
    prior: np.ndarray | None = None,
) -> np.ndarray:
    """Eq. 2 computed from scratch on a whole trajectory: the reference the incremental
    predictor must agree with (and the O(T) baseline it is benchmarked against)."""
    cost = StraightLineCost(weights, goals.positions, goals.quats)
    n = len(goals)
    log_prior = np.log(np.full(n, 1.0 / n) if prior is None else np.asarray(prior, float))
    so_far = cost.weights @ trajectory_features(positions, orientations)
    ends = np.stack([positions[0], positions[-1]])
    end_quats = np.stack([orientations[0], orientations[-1]])
    to_go = goals.per_goal_min(cost.costs(ends, end_quats))
    return log_normalize(log_prior - beta * (so_far + to_go[1] - to_go[0]))
