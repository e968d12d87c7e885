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
    clear routes or straight lines to the grasps (the route geometry made on first use)."""

    def __init__(self, scene: Scene, demo: dict, stride: int = 1):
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
        self._poses = (position, position + moved)  # now, and after the step's input
        self._moved_sq = np.einsum("tk,tk->t", moved, moved)
        self._angular_sq = np.einsum("tk,tk->t", twist[:, 3:], twist[:, 3:])
        self._orientation = orientation
        self._angular = twist[:, 3:]
        self._turned: np.ndarray | None = None  # orientation after each step's turn, on demand
        self._obstacles = tuple(scene.obstacles)
        goals = self.goals
        self._approaches = np.array([gr.approach for g in goals.goals for gr in g.grasps])
        self._pregrasps = goals.positions - PREGRASP_DISTANCE * self._approaches
        hands = np.stack(
            [
                np.broadcast_to(p[:, None, :], (self.steps, len(goals.positions), 3))
                for p in self._poses
            ]
        )
        ends = np.broadcast_to(goals.positions, hands.shape)
        self._straight = polyline_features(np.stack([hands, ends], -2))  # (2, T, n, F)
        self._route_geometry: tuple | None = None

    def _routes(self) -> tuple:
        """Route features (2, T, unique grasps, S, F), which routes are open (decided at the
        pose now, as the predictor does), the map to grasps, and which poses are inside an
        approach (straight in)."""
        if self._route_geometry is None:
            goals, pregrasps = self.goals, self._pregrasps
            ends = np.hstack([pregrasps, goals.positions]).round(9)
            _, first, place = np.unique(ends, axis=0, return_index=True, return_inverse=True)
            points = [
                route_points(p, pregrasps[first], goals.positions[first], self._obstacles)
                for p in self._poses
            ]
            features = np.stack([polyline_features(p) for p in points])
            open_ = None
            if self._obstacles:
                feasible = route_feasible(points[0], self._obstacles)
                open_ = feasible | ~feasible.any(-1, keepdims=True)
            offset = np.stack([p[:, None, :] - pregrasps[None] for p in self._poses])
            depth = np.einsum("ptnk,nk->ptn", offset, self._approaches)
            across = np.linalg.norm(offset - depth[..., None] * self._approaches, axis=-1)
            inside = (depth > 0) & (depth < PREGRASP_DISTANCE + 0.02) & (across < APPROACH_RADIUS)
            self._route_geometry = (features, open_, place.reshape(-1), inside)
        return self._route_geometry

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

    def costs(self, weights: np.ndarray, routes: bool = True) -> np.ndarray:
        """Cost-to-go (V, 2, T, n) under each of V weight vectors, to each grasp."""
        w = np.stack([validate_weights(v) for v in np.atleast_2d(weights)])  # (V, F)
        plain = w.copy()
        plain[:, ROTATION] = 0.0
        if routes:
            features, open_, place, inside = self._routes()
            route = np.einsum("ptusf,vf->vptus", features, plain)
            if open_ is not None:
                route = np.where(open_[None, None], route, np.inf)
            cost = route.min(-1)[..., place]
            straight = np.einsum("ptnf,vf->vptn", self._straight, plain)
            cost = np.where(inside[None], straight, cost)
        else:
            cost = np.einsum("ptnf,vf->vptn", self._straight, plain)
        if np.any(w[:, ROTATION] > 0):
            cost = cost + w[:, ROTATION, None, None, None] * self._rotation_angles()[None]
        return cost

    def posteriors(
        self,
        weights: np.ndarray,
        routes: bool = True,
        beta: float = DEFAULT_BETA,
        prior: np.ndarray | None = None,
    ) -> np.ndarray:
        """The belief (V, steps, G) after each step, under each of V weight vectors: what a
        GoalPredictor with those weights (and its other defaults; `routes`: obstacles the
        scene's, else None) would have said, fed the same steps."""
        to_go = self.goals.per_goal_min(self.costs(weights, routes))  # (V, 2, T, G)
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
    log-weights, idle and dt (T,). Returns the posteriors (V, T, G).

    In plain floats, one predictor at a time: over a handful of goals, numpy's cost per call
    is most of the work, and this loop runs once per step of every replay."""
    n_versions, _, n = evidence.shape
    log_prior = np.log(np.full(n, 1.0 / n) if prior is None else prior / np.sum(prior)).tolist()
    cap = max(_REFERENCE["cap"], 1.0 / n)
    log_cap = math.log(cap)
    log_rest = math.log1p(-cap) if cap < 1.0 else -math.inf
    rates = _REFERENCE["forget_rate"] + np.where(idle, _REFERENCE["idle_rate"], 0.0)
    keeps = [math.exp(-r * d) for r, d in zip(rates.tolist(), np.asarray(dt).tolist(), strict=True)]
    share_of = {keep: [(1.0 - keep) * q for q in log_prior] for keep in set(keeps)}
    out = np.empty_like(evidence)
    for v in range(n_versions):
        out[v] = _one_recursion(evidence[v].tolist(), keeps, share_of, log_prior, log_cap, log_rest)
    return np.exp(out)


def _one_recursion(evidence, keeps, share_of, log_prior, log_cap: float, log_rest: float):
    """One predictor's log beliefs after each step (GoalPredictor.update and _capped)."""
    exp, log = math.exp, math.log
    n = len(log_prior)
    post = list(log_prior)
    out = []
    for e, keep in zip(evidence, keeps, strict=True):
        share = share_of[keep]
        post = [(p + x) * keep + s for p, x, s in zip(post, e, share, strict=True)]
        top = max(post)
        z = top + log(sum(exp(p - top) for p in post))
        post = [p - z for p in post]
        if n > 1:
            k = post.index(max(post))
            if post[k] > log_cap:
                others = post[:k] + post[k + 1 :]
                most = max(others)
                if most == -math.inf:  # the others underflowed: share the rest evenly
                    post = [log_rest - log(n - 1)] * n
                else:
                    mass = most + log(sum(exp(p - most) for p in others))
                    post = [p + (log_rest - mass) for p in post]
                post[k] = log_cap
        out.append(post)
    return out
