"""Candidate trajectories to a goal, and the loss between two trajectories: the other side of
each max-margin constraint (learners/maxmargin.py).

A candidate library per goal: from the demo's start to each of the goal's grasps, by way of
its pregrasp, along every route shape the simulated strategies use (straight; one axis at a
time, in every order; up and over; around to either side) at a few sizes. The hand turns at a
constant rate from the start orientation to the grasp's. The loss is how far apart two
trajectories run: the mean distance between points at equal fractions of their length.
"""

from __future__ import annotations

import itertools

import numpy as np

from learners.features import trajectory_features
from learners.goals import Goal

POINTS_PER_METRE = 100
LOSS_SAMPLES = 32
OVER_HEIGHTS = (0.10, 0.20)
AROUND_OFFSETS = (0.10, 0.20)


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


def route_shapes(start: np.ndarray, pregrasp: np.ndarray) -> dict[str, list[np.ndarray]]:
    """Waypoints from a start to a pregrasp for every route shape."""
    shapes = {"direct": [start, pregrasp]}
    for order in itertools.permutations(range(3)):
        here, waypoints = start.copy(), [start]
        for axis in order:
            here = here.copy()
            here[axis] = pregrasp[axis]
            waypoints.append(here)
        shapes["axis-" + "".join("xyz"[a] for a in order)] = waypoints
    for height in OVER_HEIGHTS:
        top = max(start[2], pregrasp[2]) + height
        shapes[f"over-{height:.2f}"] = [
            start,
            np.array([*start[:2], top]),
            np.array([*pregrasp[:2], top]),
            pregrasp,
        ]
    flat = pregrasp[:2] - start[:2]
    side = np.array([-flat[1], flat[0]]) / (np.linalg.norm(flat) + 1e-12)
    middle = 0.5 * (start + pregrasp)
    for offset in AROUND_OFFSETS:
        for sign, name in ((1, "left"), (-1, "right")):
            detour = middle.copy()
            detour[:2] += sign * offset * side
            shapes[f"around-{name}-{offset:.2f}"] = [start, detour, pregrasp]
    return shapes


def candidate_trajectories(
    start: np.ndarray, start_quat: np.ndarray, goal: Goal
) -> list[tuple[str, np.ndarray, np.ndarray]]:
    """(name, positions, orientations) of every route shape to every grasp of a goal."""
    out = []
    for index, grasp in enumerate(goal.grasps):
        for name, waypoints in route_shapes(np.asarray(start, float), grasp.pregrasp).items():
            positions = _polyline([*waypoints, grasp.position])
            orientations = _turning(
                np.asarray(start_quat, float), grasp.orientation, len(positions)
            )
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


def _as_drawn(positions: np.ndarray, orientations: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A recorded trajectory at the candidates' spacing (~1 cm along its length), so its
    features are the path's and not the 100 Hz jitter of a hand: summed over hundreds of
    millimetre steps, noise would add centimetres of `diagonal` and `length`."""
    steps = np.linalg.norm(np.diff(positions, axis=0), axis=1)
    along = np.concatenate([[0.0], np.cumsum(steps)])
    count = max(2, int(np.ceil(along[-1] * POINTS_PER_METRE)) + 1)
    targets = np.linspace(0.0, along[-1], count)
    index = np.minimum(np.searchsorted(along, targets), len(positions) - 1)
    return positions[index], orientations[index]


def constraint_terms(
    demo_positions: np.ndarray,
    demo_orientations: np.ndarray,
    goal: Goal,
    loss_scale: float = 1.0,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """What a demo to `goal` gives the learner: its features, and the candidates' features
    and losses (each scaled by `loss_scale`) from the demo's own start."""
    demo_positions = np.asarray(demo_positions, dtype=float)
    demo_orientations = np.asarray(demo_orientations, dtype=float)
    if len(demo_positions) < 2:
        raise ValueError("a demo needs at least two points")
    cands = candidate_trajectories(demo_positions[0], demo_orientations[0], goal)
    features = np.array([trajectory_features(p, q) for _, p, q in cands])
    losses = np.array([loss_scale * trajectory_loss(demo_positions, p) for _, p, _ in cands])
    return trajectory_features(*_as_drawn(demo_positions, demo_orientations)), features, losses
