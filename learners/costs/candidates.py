"""Candidate trajectories to a goal, and the loss between two trajectories: the other side of
each max-margin constraint (learners/costs/maxmargin.py).

The candidates are the planner's routes (learners/intent/routes.py) from the demo's start to each of
the goal's grasps, every shape that keeps clear of the scene's obstacles: what the user could
have done instead. The hand turns at a constant rate from the start orientation to the
grasp's. The loss is how far apart two trajectories run: the mean distance between points at
equal fractions of their length.
"""

from __future__ import annotations

import itertools

import numpy as np

from learners.assist.policy import closest_grasp
from learners.base.goals import Goal, GoalSet
from learners.intent.features import N_FEATURES, trajectory_features
from learners.intent.routes import RouteCost, route_feasible, waypoints_of

POINTS_PER_METRE = 100
LOSS_SAMPLES = 32


def _polyline(waypoints: list[np.ndarray]) -> np.ndarray:
    """Points along straight segments between waypoints, about 1 cm apart."""
    points = [waypoints[0]]
    for a, b in itertools.pairwise(waypoints):
        n = max(1, int(np.ceil(np.linalg.norm(b - a) * POINTS_PER_METRE)))
        t = np.linspace(0.0, 1.0, n + 1)[1:, None]
        points.append(a + t * (b - a))
    return np.vstack([np.atleast_2d(p) for p in points])


def _turning(start_quat: np.ndarray, end_quat: np.ndarray, count: int) -> np.ndarray:
    """Orientations turning at a constant rate (normalised linear blend on the short arc)."""
    end = end_quat if start_quat @ end_quat >= 0 else -end_quat
    t = np.linspace(0.0, 1.0, count)[:, None]
    q = (1 - t) * start_quat + t * end
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def candidate_trajectories(
    start: np.ndarray, start_quat: np.ndarray, goal: Goal, obstacles: tuple = ()
) -> list[tuple[str, np.ndarray, np.ndarray]]:
    """(name, positions, orientations) of every clear route shape to every grasp of a goal."""
    start = np.asarray(start, dtype=float)
    start_quat = np.asarray(start_quat, dtype=float)
    routes = RouteCost(np.zeros(N_FEATURES), GoalSet([goal]), obstacles)
    points, _, _ = routes.route_features(start[None], start_quat[None])
    clear = route_feasible(points, routes.obstacles)[0]
    if not clear.any():  # a start inside an obstacle's margin: every shape, as the predictor
        clear[:] = True
    out = []
    for index, grasp in enumerate(goal.grasps):
        for shape, name in enumerate(routes.names):
            if not clear[index, shape]:
                continue
            positions = _polyline(waypoints_of(points[0, index, shape]))
            orientations = _turning(start_quat, grasp.orientation, len(positions))
            out.append((f"{name}@{index}", positions, orientations))
    return out


def _resample(positions: np.ndarray, count: int) -> np.ndarray:
    """Points at equal fractions of a trajectory's length."""
    positions = np.asarray(positions, dtype=float)
    if len(positions) == 1:
        return np.repeat(positions, count, axis=0)
    steps = np.linalg.norm(np.diff(positions, axis=0), axis=1)
    along = np.concatenate([[0.0], np.cumsum(steps)])
    if along[-1] <= 0:
        return np.repeat(positions[:1], count, axis=0)
    targets = np.linspace(0.0, along[-1], count)
    return np.column_stack([np.interp(targets, along, positions[:, k]) for k in range(3)])


def trajectory_loss(a: np.ndarray, b: np.ndarray) -> float:
    """Mean distance (m) between two trajectories' points at equal fractions of length."""
    pa, pb = _resample(a, LOSS_SAMPLES), _resample(b, LOSS_SAMPLES)
    return float(np.mean(np.linalg.norm(pa - pb, axis=1)))


def constraint_terms(
    demo_positions: np.ndarray,
    demo_orientations: np.ndarray,
    goal: Goal,
    loss_scale: float = 1.0,
    obstacles: tuple = (),
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """What a demo to `goal` gives the learner: the features of the route it took, and the
    other clear candidates' features and losses (scaled by `loss_scale`) from its start.

    The route it took is the candidate nearest to it (by the loss) among those to the grasp
    it closed at: a hand's path is that route plus noise (corners cut, wobble, a stop to
    turn), and the noise is not something the user chose. Measured raw, the demo would be a
    few centimetres longer than its own route and could never beat it; the QP would then
    spend its margin explaining noise. So the demo counts as its route, and each other
    candidate must cost more by how far it runs from that route (its loss minus the route's).
    Candidates to the goal's other grasps come along the same shape only: they tell the
    learner what the grasp choice says (turning), and nothing about routes it has already.
    """
    demo_positions = np.asarray(demo_positions, dtype=float)
    demo_orientations = np.asarray(demo_orientations, dtype=float)
    if len(demo_positions) < 2:
        raise ValueError("a demo needs at least two points")
    reached = closest_grasp(GoalSet([goal]), 0, demo_positions[-1], demo_orientations[-1])
    reached_index = next(k for k, g in enumerate(goal.grasps) if g is reached)
    cands = candidate_trajectories(demo_positions[0], demo_orientations[0], goal, obstacles)
    grasp_of = np.array([int(name.rsplit("@", 1)[1]) for name, _, _ in cands])
    shape_of = [name.rsplit("@", 1)[0] for name, _, _ in cands]
    losses = np.array([loss_scale * trajectory_loss(demo_positions, p) for _, p, _ in cands])
    own = np.flatnonzero(grasp_of == reached_index)
    if len(own) == 0:  # no clear route to that grasp: the nearest of any
        own = np.arange(len(cands))
    route = int(own[np.argmin(losses[own])])
    keep = [
        k
        for k in range(len(cands))
        if k != route and (grasp_of[k] == reached_index or shape_of[k] == shape_of[route])
    ]
    features = np.array([trajectory_features(p, q) for _, p, q in cands])
    if not keep:  # the only way there: nothing to compare it with
        keep = [route]
    relative = np.maximum(0.0, losses[keep] - losses[route])
    return features[route], features[keep], relative
