"""Replaying one recorded episode's user input through many goal predictors at once.

Offline evaluation scores every model version and baseline on every held-out demo: a
GoalPredictor per (version, demo) would repeat the same route geometry each time. The cost
of a route is linear in the weights (C = w^T f), so the features of every route from every
tick's pose, and from the pose the user's input leads to, are computed once per demo; each
predictor then costs a matrix product and the belief's recursion, run for all predictors
together. The result equals GoalPredictor.update tick by tick
(tests/learners/intent/test_replay.py): the same evidence, forgetting, idling and cap, each
tick over the dt the live belief had (on the real clock, the measured one the demo records
per tick).
"""

from __future__ import annotations

import inspect
import math
from dataclasses import dataclass

import numpy as np

from learners.base.scene import Scene
from learners.intent.features import validate_weights
from learners.intent.prediction import DEFAULT_BETA, GoalPredictor
from learners.intent.routes import (
    ROTATION,
    _rotations,
    in_approach,
    open_routes,
    polyline_features,
    route_feasible,
    route_points,
)

# the live predictor's own settings, read from it so a replay cannot drift from it
_REFERENCE = {
    name: parameter.default
    for name, parameter in inspect.signature(GoalPredictor.__init__).parameters.items()
    if name in ("cap", "forget_rate", "idle_rate", "idle_speed")
}


class EpisodeReplay:
    """An episode's user input, ready to be replayed under any weights, along the scene's
    clear routes or straight lines to the grasps (the route geometry made on first use).
    Each tick lasts the dt its live belief was updated with: the demo's `tick_dt` where it
    has one (the real clock's measured periods), else its `dt` throughout."""

    def __init__(self, scene: Scene, demo: dict, stride: int = 1):
        position = np.asarray(demo["position"], dtype=float)
        orientation = np.asarray(demo["orientation"], dtype=float)
        twist = np.asarray(demo["user_twist"], dtype=float)
        dt = tick_durations(demo, len(twist))
        if stride < 1:
            raise ValueError(f"stride must be >= 1, got {stride}")
        self.weights_per_step = np.ones(len(twist))
        if stride > 1:  # each step: the pose at its start, its ticks' input and time together
            starts = np.arange(0, len(twist), stride)
            self.weights_per_step = np.diff(np.append(starts, len(twist))).astype(float)
            step_dt = np.add.reduceat(dt, starts)
            # the mean input weighted by each tick's dt: the step moves as far as its ticks did
            twist = np.add.reduceat(twist * dt[:, None], starts, axis=0) / step_dt[:, None]
            position, orientation, dt = position[starts], orientation[starts], step_dt
        self.goals = scene.goal_set()
        self.steps, self.dt = len(twist), dt
        moved = twist[:, :3] * dt[:, None]
        self._poses = (position, position + moved)  # now, and after the step's input
        self._moved_sq = np.einsum("tk,tk->t", moved, moved)
        self._angular_sq = np.einsum("tk,tk->t", twist[:, 3:], twist[:, 3:])
        self._orientation = orientation
        self._linear, self._angular = twist[:, :3], twist[:, 3:]
        self._turned: np.ndarray | None = None  # orientation after each step's turn, on demand
        self._obstacles = tuple(scene.obstacles)
        goals = self.goals
        grasps = [gr for g in goals.goals for gr in g.grasps]
        self._approaches = np.array([gr.approach for gr in grasps])
        self._pregrasps = np.array([gr.pregrasp for gr in grasps])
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
            hands = np.concatenate(self._poses)  # now and after, in one call each
            points = route_points(hands, pregrasps[first], goals.positions[first], self._obstacles)
            features = polyline_features(points).reshape(2, self.steps, *points.shape[1:3], -1)
            open_ = None
            if self._obstacles:  # decided at the pose now, as the predictor does
                open_ = open_routes(route_feasible(points[: self.steps], self._obstacles))
            inside = np.stack([in_approach(p, pregrasps, self._approaches) for p in self._poses])
            self._route_geometry = (features, open_, place.reshape(-1), inside)
        return self._route_geometry

    def _rotation_angles(self) -> np.ndarray:
        """(2, T, n): the hand's angle to each grasp now and after the tick's turn."""
        if self._turned is None:
            self._turned = turned(self._orientation, self._angular, self.dt)
        quats = self.goals.quats
        return np.stack([_rotations(q, quats) for q in (self._orientation, self._turned)])

    def costs(self, weights: np.ndarray, routes: bool = True) -> np.ndarray:
        """Cost-to-go (V, 2, T, n) under each of V weight vectors, to each grasp (the route
        costs one matrix product for all weights)."""
        w = np.stack([validate_weights(v) for v in np.atleast_2d(weights)])  # (V, F)
        plain = w.copy()
        plain[:, ROTATION] = 0.0
        straight = self._straight @ plain.T  # (2, T, n, V)
        if routes:
            features, open_, place, inside = self._routes()
            route = features @ plain.T  # (2, T, U, S, V)
            if open_ is not None:
                route = np.where(open_[None, ..., None], route, np.inf)
            cost = np.where(inside[..., None], straight, route.min(axis=3)[:, :, place])
        else:
            cost = straight
        if np.any(w[:, ROTATION] > 0):
            cost = cost + self._rotation_angles()[..., None] * w[:, ROTATION]
        return np.moveaxis(cost, -1, 0)

    def evidence(
        self, weights: np.ndarray, routes: bool = True, beta: float = DEFAULT_BETA
    ) -> Evidence:
        """What the belief's recursion is fed under each of V weight vectors (`routes`: the
        predictor's obstacles the scene's, else None)."""
        to_go = self.goals.per_goal_min(self.costs(weights, routes))  # (V, 2, T, G)
        return Evidence(-beta * (to_go[:, 1] - to_go[:, 0]), self._idle(), self.dt)

    def posteriors(
        self, weights: np.ndarray, routes: bool = True, beta: float = DEFAULT_BETA
    ) -> np.ndarray:
        """The belief (V, steps, G) after each step, under each of V weight vectors: what a
        GoalPredictor with those weights (and its other defaults) would have said, fed the
        same steps."""
        return beliefs([self.evidence(weights, routes, beta)])[0]

    def live_beliefs(self, predictor: GoalPredictor) -> np.ndarray:
        """The belief (steps, G) of a live GoalPredictor fed the same steps one at a time, as
        the services feed it ticks: what `posteriors` equals, and the unbatched baseline
        `assist bench eval` times the batched replay against."""
        predictor.reset()
        out = np.empty((self.steps, len(self.goals.goals)))
        position = self._poses[0]
        for t in range(self.steps):
            out[t] = predictor.update(
                position[t], self._orientation[t], self._linear[t], self._angular[t], self.dt[t]
            )
        return out

    def _idle(self) -> np.ndarray:
        idle = _REFERENCE["idle_speed"] * np.asarray(self.dt)
        return (self._moved_sq < idle * idle) & (
            self._angular_sq < (10 * _REFERENCE["idle_speed"]) ** 2
        )


def tick_durations(demo: dict, ticks: int) -> np.ndarray:
    """Each of a demo's `ticks` ticks' dt: its `tick_dt` where it has one, else its `dt`."""
    per_tick = demo.get("tick_dt")
    dt = np.asarray(demo["dt"] if per_tick is None else per_tick, dtype=float)
    if dt.shape not in ((), (ticks,)):
        raise ValueError(f"tick_dt has {len(dt)} values for {ticks} ticks")
    if not ticks or not np.all(np.isfinite(dt) & (dt > 0)):
        raise ValueError("a replay needs ticks and a finite dt > 0")
    return np.broadcast_to(dt, (ticks,))


@dataclass(frozen=True)
class Evidence:
    """One replay's input to the belief's recursion: per predictor, step and goal, the
    change of log-weight (V, T, G); which steps were idle, and their lengths (T,)."""

    log_odds: np.ndarray
    idle: np.ndarray
    dt: np.ndarray


def beliefs(replays: list[Evidence]) -> list[np.ndarray]:
    """The predictor's update, step by step (forget toward a uniform prior, faster when
    idle; add the evidence; normalise; cap the top goal), for every predictor of many
    replays at once: the posteriors (V, T, G) of each.

    The replays are stacked as rows, shorter ones and fewer goals padded (a padded goal has
    log-weight -inf throughout, so it never takes probability): one numpy step for all of
    them, where a step per replay would cost numpy's per-call overhead each time."""
    if not replays:
        return []
    rows = sum(len(r.log_odds) for r in replays)
    steps = max(r.log_odds.shape[1] for r in replays)
    width = max(r.log_odds.shape[2] for r in replays)
    evidence = np.zeros((steps, rows, width))
    log_prior = np.full((rows, width), -np.inf)
    keeps = np.ones((steps, rows, 1))
    log_cap, log_rest, others = np.zeros(rows), np.zeros(rows), np.ones(rows)
    start = 0
    for r in replays:
        v, t, g = r.log_odds.shape
        here = slice(start, start + v)
        evidence[:t, here, :g] = np.moveaxis(r.log_odds, 1, 0)
        log_prior[here, :g] = math.log(1.0 / g)
        rate = _REFERENCE["forget_rate"] + np.where(r.idle, _REFERENCE["idle_rate"], 0.0)
        keeps[:t, here, 0] = np.exp(-rate * np.asarray(r.dt))[:, None]
        cap = max(_REFERENCE["cap"], 1.0 / g)
        log_cap[here] = math.log(cap)
        log_rest[here] = math.log1p(-cap) if cap < 1.0 else -math.inf
        others[here] = max(1, g - 1)
        start += v
    share_of_prior = np.where(np.isfinite(log_prior), log_prior, 0.0)
    log_post = log_prior.copy()
    out = np.empty((steps, rows, width))
    index = np.arange(rows)
    for t in range(steps):
        keep = keeps[t]
        log_post = (log_post + evidence[t]) * keep + (1.0 - keep) * share_of_prior
        top = log_post.max(axis=1, keepdims=True)
        log_post = log_post - (top + np.log(np.exp(log_post - top).sum(axis=1, keepdims=True)))
        log_post = _capped(log_post, index, log_cap, log_rest, others, log_prior)
        out[t] = log_post
    out = np.exp(np.moveaxis(out, 0, 1))
    result, start = [], 0
    for r in replays:
        v, t, g = r.log_odds.shape
        result.append(out[start : start + v, :t, :g])
        start += v
    return result


def _capped(log_post, index, log_cap, log_rest, others, log_prior) -> np.ndarray:
    """GoalPredictor._capped, row by row: no goal above the cap, the rest shared among the
    others as they were (evenly where they underflowed)."""
    top = log_post.argmax(axis=1)
    over = log_post[index, top] > log_cap
    if not over.any():
        return log_post
    rest = log_post.copy()
    rest[index, top] = -np.inf
    most = rest.max(axis=1)
    finite = np.isfinite(most)
    safe = np.where(finite, most, 0.0)
    mass = safe + np.log(np.exp(rest - safe[:, None]).sum(axis=1))
    even = np.where(np.isfinite(log_prior), (log_rest - np.log(others))[:, None], -np.inf)
    capped = np.where(finite[:, None], log_post + (log_rest - mass)[:, None], even)
    capped[index, top] = log_cap
    return np.where(over[:, None], capped, log_post)


def turned(quats: np.ndarray, angular: np.ndarray, dt: np.ndarray) -> np.ndarray:
    """geometry.integrate_angular_velocity for many steps at once: each orientation (T, 4)
    after turning at its angular velocity (T, 3) for its dt (T,)."""
    rotvec = angular * np.asarray(dt)[:, None]
    angle = np.sqrt(np.einsum("tk,tk->t", rotvec, rotvec))
    small = angle < 1e-12
    safe = np.where(small, 1.0, angle)
    scale = np.where(small, 0.5, np.sin(0.5 * safe) / safe)
    w = np.where(small, 1.0, np.cos(0.5 * safe))
    turn = np.column_stack([rotvec * scale[:, None], w])
    turn[small] /= np.sqrt(1.0 + 0.25 * angle[small] ** 2)[:, None]
    ax, ay, az, aw = turn.T
    bx, by, bz, bw = quats.T
    out = np.column_stack(
        [
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz,
        ]
    )
    return out / np.linalg.norm(out, axis=1, keepdims=True)
