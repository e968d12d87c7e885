"""Replaying one recorded episode's user input through many goal predictors at once.

Offline evaluation scores every model version and baseline on every held-out demo: a
GoalPredictor per (version, demo) would repeat the same route geometry each time. The cost
of a route is linear in the weights (C = w^T f), so the features of every route from every
tick's pose, and from the pose the user's input leads to, are computed once per demo; each
predictor then costs a matrix product and the belief's recursion, run for all predictors
together. The result equals GoalPredictor.update tick by tick (tests/learners/test_replay.py):
the same evidence, forgetting, idling and cap.
"""

from __future__ import annotations

import inspect
import math

import numpy as np

from learners.features import validate_weights
from learners.geometry import integrate_angular_velocity
from learners.goals import PREGRASP_DISTANCE
from learners.prediction import DEFAULT_BETA, GoalPredictor
from learners.routes import (
    APPROACH_RADIUS,
    ROTATION,
    _rotations,
    polyline_features,
    route_feasible,
    route_points,
)
from learners.scene import Scene

# the live predictor's own settings, read from it so a replay cannot drift from it
_REFERENCE = {
    name: parameter.default
    for name, parameter in inspect.signature(GoalPredictor.__init__).parameters.items()
    if name in ("cap", "forget_rate", "idle_rate", "idle_speed")
}


class EpisodeReplay:
    """An episode's user input, ready to be replayed under any weights, along the scene's
    clear routes (`routes`) or straight lines to the grasps."""

    def __init__(self, scene: Scene, demo: dict, routes: bool = True, stride: int = 1):
        position = np.asarray(demo["position"], dtype=float)
        orientation = np.asarray(demo["orientation"], dtype=float)
        twist = np.asarray(demo["user_twist"], dtype=float)
        dt = float(demo["dt"])
        if not (math.isfinite(dt) and dt > 0) or not len(twist):
            raise ValueError("a replay needs ticks and a finite dt > 0")
        if stride < 1:
            raise ValueError(f"stride must be >= 1, got {stride}")
        self.weights_per_step = np.ones(len(twist))
        if stride > 1:  # each step: the pose at its start, the mean input over its ticks
            starts = np.arange(0, len(twist), stride)
            self.weights_per_step = np.diff(np.append(starts, len(twist))).astype(float)
            twist = np.add.reduceat(twist, starts, axis=0) / self.weights_per_step[:, None]
            position, orientation = position[starts], orientation[starts]
            dt = dt * self.weights_per_step
        dt = np.broadcast_to(np.asarray(dt, dtype=float), (len(twist),))
        self.goals = scene.goal_set()
        self.steps, self.dt = len(twist), dt
        moved = twist[:, :3] * dt[:, None]
        after = position + moved
        self._moved_sq = np.einsum("tk,tk->t", moved, moved)
        self._angular_sq = np.einsum("tk,tk->t", twist[:, 3:], twist[:, 3:])
        self._orientation = orientation
        self._angular = twist[:, 3:]
        self._turned: np.ndarray | None = None  # orientation after each tick's turn, on demand
        goals = self.goals
        self._approaches = np.array([gr.approach for g in goals.goals for gr in g.grasps])
        pregrasps = goals.positions - PREGRASP_DISTANCE * self._approaches
        self._routes = routes
        obstacles = tuple(scene.obstacles) if routes else ()
        # features (2, T, n_or_unique, S, F) of the pose now and after the input
        if routes:
            ends = np.hstack([pregrasps, goals.positions]).round(9)
            _, first, place = np.unique(ends, axis=0, return_index=True, return_inverse=True)
            self._place = place.reshape(-1)
            points = [
                route_points(p, pregrasps[first], goals.positions[first], obstacles)
                for p in (position, after)
            ]
            self._features = np.stack([polyline_features(p) for p in points])
            if obstacles:
                feasible = route_feasible(points[0], obstacles)  # decided at the pose now
                self._open = feasible | ~feasible.any(-1, keepdims=True)
            else:
                self._open = None
            offset = np.stack([p[:, None, :] - pregrasps[None] for p in (position, after)])
            depth = np.einsum("ptnk,nk->ptn", offset, self._approaches)
            across = np.linalg.norm(offset - depth[..., None] * self._approaches, axis=-1)
            self._inside = (
                (depth > 0) & (depth < PREGRASP_DISTANCE + 0.02) & (across < APPROACH_RADIUS)
            )
        else:
            self._place = None
            self._open = None
            self._inside = None
        hands = np.stack(
            [
                np.broadcast_to(p[:, None, :], (self.steps, len(pregrasps), 3))
                for p in (position, after)
            ]
        )
        ends = np.broadcast_to(goals.positions, hands.shape)
        self._straight = polyline_features(np.stack([hands, ends], -2))  # (2, T, n, F)

    def _rotation_angles(self) -> np.ndarray:
        """(2, T, n): the hand's angle to each grasp now and after the tick's turn."""
        if self._turned is None:
            self._turned = np.array(
                [
                    integrate_angular_velocity(q, w, dt)
                    for q, w, dt in zip(self._orientation, self._angular, self.dt, strict=True)
                ]
            )
        quats = self.goals.quats
        return np.stack([_rotations(q, quats) for q in (self._orientation, self._turned)])

    def costs(self, weights: np.ndarray) -> np.ndarray:
        """Cost-to-go (V, 2, T, n) under each of V weight vectors, to each grasp."""
        w = np.stack([validate_weights(v) for v in np.atleast_2d(weights)])  # (V, F)
        plain = w.copy()
        plain[:, ROTATION] = 0.0
        if self._routes:
            route = np.einsum("ptusf,vf->vptus", self._features, plain)
            if self._open is not None:
                route = np.where(self._open[None, None], route, np.inf)
            cost = route.min(-1)[..., self._place]
            straight = np.einsum("ptnf,vf->vptn", self._straight, plain)
            cost = np.where(self._inside[None], straight, cost)
        else:
            cost = np.einsum("ptnf,vf->vptn", self._straight, plain)
        if np.any(w[:, ROTATION] > 0):
            cost = cost + w[:, ROTATION, None, None, None] * self._rotation_angles()[None]
        return cost

    def posteriors(
        self, weights: np.ndarray, beta: float = DEFAULT_BETA, prior: np.ndarray | None = None
    ) -> np.ndarray:
        """The belief (V, steps, G) after each step, under each of V weight vectors: what a
        GoalPredictor with those weights (and its other defaults) would have said, fed the
        same steps."""
        to_go = self.goals.per_goal_min(self.costs(weights))  # (V, 2, T, G)
        evidence = -beta * (to_go[:, 1] - to_go[:, 0])  # (V, T, G)
        return belief_recursion(evidence, self._idle(), self.dt, prior)

    def _idle(self) -> np.ndarray:
        idle = _REFERENCE["idle_speed"] * np.asarray(self.dt)
        return (self._moved_sq < idle * idle) & (
            self._angular_sq < (10 * _REFERENCE["idle_speed"]) ** 2
        )


def belief_recursion(
    evidence: np.ndarray, idle: np.ndarray, dt: np.ndarray, prior: np.ndarray | None = None
) -> np.ndarray:
    """The predictor's per-step update (forget toward the prior, faster when idle; add the
    evidence; normalise; cap the top goal) for V predictors at once: evidence (V, T, G) of
    log-weights, idle and dt (T,). Returns the posteriors (V, T, G)."""
    n_versions, ticks, n = evidence.shape
    log_prior = np.log(np.full(n, 1.0 / n) if prior is None else prior / np.sum(prior))
    cap = max(_REFERENCE["cap"], 1.0 / n)
    log_cap = math.log(cap)
    log_rest = math.log1p(-cap) if cap < 1.0 else -math.inf
    rates = _REFERENCE["forget_rate"] + np.where(idle, _REFERENCE["idle_rate"], 0.0)
    keeps = np.exp(-rates * dt).tolist()
    log_post = np.broadcast_to(log_prior, (n_versions, n)).copy()
    out = np.empty_like(evidence)
    rows = np.arange(n_versions)
    for t in range(ticks):
        keep = keeps[t]
        log_post = (log_post + evidence[:, t]) * keep + (1.0 - keep) * log_prior
        top_value = log_post.max(axis=1, keepdims=True)
        log_post = log_post - (
            top_value + np.log(np.exp(log_post - top_value).sum(axis=1, keepdims=True))
        )
        if n > 1:
            log_post = _capped(log_post, rows, log_cap, log_rest)
        out[:, t] = np.exp(log_post)
    return out


def _capped(log_post: np.ndarray, rows: np.ndarray, log_cap: float, log_rest: float):
    """GoalPredictor._capped, for each row."""
    top = log_post.argmax(axis=1)
    over = log_post[rows, top] > log_cap
    if not over.any():
        return log_post
    others = log_post.copy()
    others[rows, top] = -np.inf
    most = others.max(axis=1)
    with np.errstate(invalid="ignore"):
        mass = most + np.log(np.exp(others - most[:, None]).sum(axis=1))
    n_others = log_post.shape[1] - 1
    capped = np.where(
        np.isfinite(most)[:, None],
        log_post + (log_rest - mass)[:, None],
        np.full_like(log_post, log_rest - math.log(n_others)),
    )
    capped[rows, top] = log_cap
    return np.where(over[:, None], capped, log_post)
