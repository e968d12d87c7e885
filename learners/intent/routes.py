"""The routes a person can take to a grasp, and the cost-to-go C*(x -> G) under weights w as
the cheapest of them: the planner of max-margin planning, shared by the predictor (eq. 2),
the learner's candidates and the simulated users who choose by hidden weights.

A route runs from the hand to a grasp's pregrasp and then straight in to the grasp, along one
of a fixed set of shapes:

    direct            straight to the pregrasp
    axis-<order>      one axis at a time, in each of the 6 orders
    over-<rise>       up to a height clear of every obstacle (plus `rise`), across, down
    over-axis-<xy|yx> the same, crossing one axis at a time
    around-<side>-<o> a sideways detour of `o` at the midpoint, to either side
    wall<k>-<side>    past either end of obstacle k (by its near and far corners)

Routes that pass through an obstacle (grown by CLEARANCE; the first leg, which starts at the
hand, only by FIRST_LEG_CLEARANCE) are not offered. With obstacles only in the way of some
shapes, the weights decide among the rest: length prefers the shortest, `low` prefers over,
`dz` prefers around, `diagonal` prefers axis routes. Once the hand is in a grasp's approach
(past the pregrasp, near the line in), the route is straight to the grasp.

Everything is vectorised over poses x grasps x shapes, on routes padded to the same number of
points (a repeated point adds nothing to any feature). Obstacles are treated as axis-aligned
boxes (the scenes' walls have no yaw).
"""

from __future__ import annotations

import itertools

import numpy as np

from learners.base.goals import PREGRASP_DISTANCE, GoalSet
from learners.base.scene import Box
from learners.intent.features import N_FEATURES, segments_lowness, validate_weights

CLEARANCE = 0.06
FIRST_LEG_CLEARANCE = 0.01
OVER_RISES = (0.0, 0.10)
OVER_MARGIN = 0.02
OVER_MAX_HEIGHT = 0.48
AROUND_OFFSETS = (0.10, 0.20)
WALL_END_MARGIN = 0.05
APPROACH_RADIUS = 0.03
POINTS = 6  # hand, up to three vias, pregrasp, grasp
ROTATION = 5


def shape_names(n_obstacles: int) -> tuple[str, ...]:
    names = ["direct"]
    orders = itertools.permutations("xyz")
    names += ["axis-" + "".join(order) for order in orders]
    names += [f"over-{rise:.2f}" for rise in OVER_RISES]
    names += ["over-axis-xy", "over-axis-yx"]
    names += [f"around-{side}-{o:.2f}" for o in AROUND_OFFSETS for side in ("left", "right")]
    names += [f"wall{k}-{side}" for k in range(n_obstacles) for side in ("left", "right")]
    return tuple(names)


def _with(points: np.ndarray, axis: int, values: np.ndarray) -> np.ndarray:
    out = points.copy()
    out[..., axis] = values[..., axis] if values.ndim == points.ndim else values
    return out


def route_points(
    hands: np.ndarray, pregrasps: np.ndarray, grasps: np.ndarray, obstacles: tuple[Box, ...]
) -> np.ndarray:
    """Points (m, n, S, POINTS, 3) of every shape from m hand positions to n grasps."""
    m, n = len(hands), len(pregrasps)
    x = np.broadcast_to(hands[:, None, :], (m, n, 3))
    p = np.broadcast_to(pregrasps[None, :, :], (m, n, 3))
    g = np.broadcast_to(grasps[None, :, :], (m, n, 3))
    shapes: list[list[np.ndarray]] = [[x, p, p, p]]
    for order in itertools.permutations(range(3)):
        first = _with(x, order[0], p)
        shapes.append([x, first, _with(first, order[1], p), p])
    top = max((b.center[2] + b.half_extents[2] for b in obstacles), default=0.0)
    clear = top + CLEARANCE + OVER_MARGIN if obstacles else 0.0
    level = np.maximum(np.maximum(x[..., 2], p[..., 2]), clear)
    for rise in OVER_RISES:
        height = np.minimum(level + rise, OVER_MAX_HEIGHT)[..., None]
        up = np.concatenate([x[..., :2], height], axis=-1)
        across = np.concatenate([p[..., :2], height], axis=-1)
        shapes.append([x, up, across, p])
    height = np.minimum(level, OVER_MAX_HEIGHT)[..., None]
    up = np.concatenate([x[..., :2], height], axis=-1)
    across = np.concatenate([p[..., :2], height], axis=-1)
    shapes.append([x, up, _with(up, 0, across), across])
    shapes.append([x, up, _with(up, 1, across), across])
    flat = p[..., :2] - x[..., :2]
    side = np.stack([-flat[..., 1], flat[..., 0]], axis=-1)
    side /= np.linalg.norm(side, axis=-1, keepdims=True) + 1e-12
    middle = 0.5 * (x + p)
    for offset in AROUND_OFFSETS:
        for sign in (1.0, -1.0):
            via = middle.copy()
            via[..., :2] += sign * offset * side
            shapes.append([x, via, p, p])
    for box in obstacles:
        reach_x = box.half_extents[0] + CLEARANCE + WALL_END_MARGIN
        reach_y = box.half_extents[1] + CLEARANCE + WALL_END_MARGIN
        for sign in (1.0, -1.0):
            near = middle.copy()
            near[..., 0] = box.center[0] - reach_x
            near[..., 1] = box.center[1] + sign * reach_y
            far = near.copy()
            far[..., 0] = box.center[0] + reach_x
            shapes.append([x, near, far, p])
    # every shape: its points, padded with the pregrasp, then the grasp
    out = np.empty((m, n, len(shapes), POINTS, 3))
    for s, points in enumerate(shapes):
        for k, point in enumerate(points):
            out[:, :, s, k] = point
        out[:, :, s, len(points) : POINTS - 1] = p[:, :, None, :]
        out[:, :, s, POINTS - 1] = g
    return out


def polyline_features(points: np.ndarray) -> np.ndarray:
    """Features (..., N_FEATURES) of polylines (..., K, 3), rotation left at 0 (added per
    grasp: it does not depend on the route). Sums over the few segments and coordinates add
    slices in order: numpy's reduction over a short axis costs more than the additions, and
    this runs every tick of a route predictor."""
    d = points[..., 1:, :] - points[..., :-1, :]
    along = np.abs(d)
    x, y, z = along[..., 0], along[..., 1], along[..., 2]
    lengths = np.sqrt(np.einsum("...k,...k->...", d, d))
    low = lengths * segments_lowness(np.ascontiguousarray(points[..., 2]))
    f = np.zeros((*points.shape[:-2], N_FEATURES))
    for index, per_segment in enumerate((lengths, x, y, z, low)):
        f[..., index] = _segment_sum(per_segment)
    f[..., 6] = _segment_sum(np.maximum(0.0, x + y + z - lengths))
    return f


def _segment_sum(values: np.ndarray) -> np.ndarray:
    """The sum over the last (short) axis, slice by slice."""
    out = values[..., 0].copy()
    for k in range(1, values.shape[-1]):
        out += values[..., k]
    return out


def segments_hit(a: np.ndarray, b: np.ndarray, box: Box, inflate: float) -> np.ndarray:
    """Whether each segment a-b (..., 3) passes through `box` grown by `inflate` (slab test)."""
    low = box.center - box.half_extents - inflate
    high = box.center + box.half_extents + inflate
    d = b - a
    # along an axis the segment does not move on, a step of 1e-300 puts both slab times far
    # out on the side of the box the segment is on: inside the slab, (-huge, +huge); outside,
    # both on one side, a miss
    inverse = 1.0 / np.where(np.abs(d) < 1e-12, 1e-300, d)
    t_low, t_high = (low - a) * inverse, (high - a) * inverse
    near, far = np.minimum(t_low, t_high), np.maximum(t_low, t_high)
    # over the three axes by slices: a reduction over a short axis costs more than this
    enter = np.maximum(np.maximum(near[..., 0], near[..., 1]), np.maximum(near[..., 2], 0.0))
    leave = np.minimum(np.minimum(far[..., 0], far[..., 1]), np.minimum(far[..., 2], 1.0))
    return enter <= leave


def route_feasible(points: np.ndarray, obstacles: tuple[Box, ...]) -> np.ndarray:
    """Which routes (..., POINTS, 3) keep clear of every obstacle. The last leg (the approach
    into the grasp) is the grasp filter's business, not this test's."""
    ok = np.ones(points.shape[:-2], dtype=bool)
    for box in obstacles:
        ok &= ~segments_hit(points[..., 0, :], points[..., 1, :], box, FIRST_LEG_CLEARANCE)
        middle = segments_hit(points[..., 1:-2, :], points[..., 2:-1, :], box, CLEARANCE)
        for k in range(middle.shape[-1]):
            ok &= ~middle[..., k]
    return ok


def open_routes(feasible: np.ndarray) -> np.ndarray:
    """The routes (..., S) the cost-to-go may take: the clear ones; where none is clear (a
    hand inside an obstacle's margin), all of them, the cheapest anyway."""
    return feasible | ~feasible.any(-1, keepdims=True)


def in_approach(positions: np.ndarray, pregrasps: np.ndarray, approaches: np.ndarray):
    """Which hands (m, 3) are in which grasps' approach (n): past the pregrasp, near the
    line in, where the way to the grasp is straight in. (m, n)."""
    offset = positions[:, None, :] - pregrasps[None, :, :]
    depth = np.einsum("mnk,nk->mn", offset, approaches)
    across = np.linalg.norm(offset - depth[..., None] * approaches[None], axis=-1)
    return (depth > 0) & (depth < PREGRASP_DISTANCE + 0.02) & (across < APPROACH_RADIUS)


def _rotations(quats: np.ndarray, grasp_quats: np.ndarray) -> np.ndarray:
    dots = np.abs(quats @ grasp_quats.T)
    return 2.0 * np.arccos(np.minimum(1.0, dots))


class RouteCost:
    """Cost-to-go min over routes of w^T f, from hand poses to a scene's grasps.

    The same interface as features.StraightLineCost, so the predictor takes either. Grasps
    that differ only in orientation (a top grasp closing either way) share their routes:
    the routes are built once per distinct (pregrasp, grasp) and the turn added per grasp.
    """

    def __init__(self, weights: np.ndarray, goals: GoalSet, obstacles: tuple[Box, ...] = ()):
        self.weights = validate_weights(weights)
        self.goals = goals
        self.obstacles = tuple(obstacles)
        grasps = [gr for goal in goals.goals for gr in goal.grasps]
        self.grasp_positions = goals.positions
        self.grasp_quats = goals.quats
        self.pregrasps = np.array([gr.pregrasp for gr in grasps])
        self.approaches = np.array([gr.approach for gr in grasps])
        self.names = shape_names(len(self.obstacles))
        ends = np.hstack([self.pregrasps, self.grasp_positions]).round(9)
        _, first, self._place = np.unique(ends, axis=0, return_index=True, return_inverse=True)
        self._place = self._place.reshape(-1)
        self._pregrasps, self._grasps = self.pregrasps[first], self.grasp_positions[first]
        self._route_weights = self.weights.copy()
        self._route_weights[ROTATION] = 0.0

    def route_features(self, positions: np.ndarray, quats: np.ndarray):
        """Points (m, n, S, POINTS, 3), features (m, n, S, F) and feasibility (m, n, S)."""
        points = route_points(positions, self.pregrasps, self.grasp_positions, self.obstacles)
        f = polyline_features(points)
        f[..., ROTATION] = _rotations(quats, self.grasp_quats)[:, :, None]
        return points, f, route_feasible(points, self.obstacles)

    def costs(self, positions: np.ndarray, quats: np.ndarray) -> np.ndarray:
        """Costs (m, n) from each of m poses to each of the n grasps.

        Which routes are clear is decided from the first pose and kept for the others: the
        predictor compares the pose now with the pose a tick later, and a route that closes
        between the two would count as evidence. (It also halves the cost of a call.)"""
        positions = np.asarray(positions, dtype=float)
        quats = np.asarray(quats, dtype=float)
        points = route_points(positions, self._pregrasps, self._grasps, self.obstacles)
        route_costs = polyline_features(points) @ self._route_weights
        if self.obstacles:
            feasible = route_feasible(points[:1], self.obstacles)
            # where no shape is clear (a hand inside an obstacle's margin), the cheapest
            open_ = open_routes(feasible)
            route_costs = np.where(open_, route_costs, np.inf)
        cost = route_costs.min(-1)[:, self._place]
        # in a grasp's approach (past the pregrasp, near the line in): straight in
        inside = in_approach(positions, self.pregrasps, self.approaches)
        if inside.any():
            shape = (*inside.shape, 3)
            ends = np.broadcast_to(self.grasp_positions[None], shape)
            hands = np.broadcast_to(positions[:, None, :], shape)
            straight = polyline_features(np.stack([hands, ends], -2))
            cost = np.where(inside, straight @ self._route_weights, cost)
        if self.weights[ROTATION] > 0:
            cost = cost + self.weights[ROTATION] * _rotations(quats, self.grasp_quats)
        return cost

    def best_route(self, position: np.ndarray, quat: np.ndarray, grasp_indices):
        """(grasp, shape) of the cheapest clear route from one pose among some grasps, and
        the route's points."""
        grasp_indices = list(grasp_indices)
        points, f, feasible = self.route_features(position[None], quat[None])
        c = np.where(feasible[0], f[0] @ self.weights, np.inf)[grasp_indices]
        if not np.isfinite(c).any():  # nothing clear: the cheapest anyway
            c = (f[0] @ self.weights)[grasp_indices]
        g, shape = np.unravel_index(int(np.argmin(c)), c.shape)
        grasp = grasp_indices[int(g)]
        return grasp, int(shape), points[0, grasp, int(shape)]


def waypoints_of(points: np.ndarray) -> list[np.ndarray]:
    """A padded route's distinct points, in order (repeats and sub-millimetre steps dropped)."""
    out = [points[0]]
    for point in points[1:]:
        if np.linalg.norm(point - out[-1]) > 1e-3:
            out.append(point)
    return out
