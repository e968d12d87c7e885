"""Trajectory features that add up over segments, and the cost C = w^T f built from them.

Every feature is a sum over the trajectory's segments, so the cost of a trajectory so far
can be carried forward one segment at a time (what makes the goal posterior incremental).
Positions are the grasp point's, in metres; orientations are the hand's quaternions.

Features, in order:
    length     Euclidean path length (m): the abstract's "sum of squared velocities" at
               constant speed, and the default cost.
    dx, dy, dz path length along each axis (m): a user who moves one axis at a time is cheap
               under these and expensive under `length`; dz also prices going over things.
    low        path length spent below the height that clears everything on these tables,
               weighted by how far below: integral of max(0, 1 - z / CLEARANCE_HEIGHT) ds
               (m). Users who go over obstacles pay for being low.
    rotation   angle turned by the hand (rad).
    diagonal   how much of the path is not along an axis: per segment, its length along the
               three axes minus its Euclidean length (m), 0 for a move along one axis. A
               user who moves one axis at a time pays for diagonal moves; `dx`, `dy`, `dz`
               alone cannot say this (a monotone straight line and an axis route travel
               the same distance along each axis).
"""

from __future__ import annotations

import numpy as np

FEATURE_NAMES: tuple[str, ...] = ("length", "dx", "dy", "dz", "low", "rotation", "diagonal")
N_FEATURES = len(FEATURE_NAMES)
CLEARANCE_HEIGHT = 0.40  # above the tallest wall (0.36 m) with the hand's clearance
DEFAULT_WEIGHTS = np.array([1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])


def validate_weights(weights: np.ndarray) -> np.ndarray:
    """Weights as a float array of the right shape, finite and non-negative, or a ValueError."""
    w = np.asarray(weights, dtype=float)
    if w.shape != (N_FEATURES,):
        raise ValueError(f"weights must have {N_FEATURES} entries {FEATURE_NAMES}, got {w.shape}")
    if not np.all(np.isfinite(w)) or np.any(w < 0):
        raise ValueError(f"weights must be finite and >= 0, got {w.tolist()}")
    return w


def _low_antiderivative(z: np.ndarray) -> np.ndarray:
    h = CLEARANCE_HEIGHT
    return np.where(z < h, z - z * z / (2.0 * h), 0.5 * h)


def _mean_lowness(z0: np.ndarray, z1: np.ndarray) -> np.ndarray:
    """Mean of max(0, 1 - z/h) along a straight segment from height z0 to z1."""
    dz = z1 - z0
    flat = np.abs(dz) < 1e-9
    safe_dz = np.where(flat, 1.0, dz)
    sloped = (_low_antiderivative(z1) - _low_antiderivative(z0)) / safe_dz
    mid = 0.5 * (z0 + z1)
    return np.where(flat, np.maximum(0.0, 1.0 - mid / CLEARANCE_HEIGHT), sloped)


def segments_lowness(z: np.ndarray) -> np.ndarray:
    """_mean_lowness of every segment of polylines whose points have heights z (..., K):
    (..., K - 1), the antiderivative taken once per point rather than twice per segment."""
    h = CLEARANCE_HEIGHT
    low = np.minimum(z, h)
    antiderivative = low - low * low / (2.0 * h)
    dz = z[..., 1:] - z[..., :-1]
    flat = np.abs(dz) < 1e-9
    sloped = (antiderivative[..., 1:] - antiderivative[..., :-1]) / np.where(flat, 1.0, dz)
    mid = 0.5 * (z[..., :-1] + z[..., 1:])
    return np.where(flat, np.maximum(0.0, 1.0 - mid / h), sloped)


def trajectory_features(positions: np.ndarray, orientations: np.ndarray) -> np.ndarray:
    """Features of a whole trajectory (T, 3) / (T, 4): the sum of its segments' features."""
    positions = np.asarray(positions, dtype=float)
    orientations = np.asarray(orientations, dtype=float)
    if len(positions) < 2:
        return np.zeros(N_FEATURES)
    d = np.diff(positions, axis=0)
    lengths = np.linalg.norm(d, axis=1)
    low = lengths * _mean_lowness(positions[:-1, 2], positions[1:, 2])
    dots = np.abs(np.sum(orientations[:-1] * orientations[1:], axis=1))
    rotation = 2.0 * np.arccos(np.minimum(1.0, dots))
    along_axes = np.abs(d).sum(axis=0)
    diagonal = along_axes.sum() - lengths.sum()
    return np.concatenate(
        [[lengths.sum()], along_axes, [low.sum(), rotation.sum(), max(0.0, diagonal)]]
    )


class StraightLineCost:
    """Cost-to-go w^T f of straight moves from a hand pose to a fixed set of grasp poses.

    Vectorised over grasps and over a few query poses at once (the predictor asks for the
    pose now and the pose after the user's input in one call). Features whose weight is zero
    are skipped, which is what keeps the default cost cheap.
    """

    def __init__(self, weights: np.ndarray, grasp_positions: np.ndarray, grasp_quats: np.ndarray):
        self.weights = validate_weights(weights)
        self.grasp_positions = np.asarray(grasp_positions, dtype=float)
        self.grasp_quats = np.asarray(grasp_quats, dtype=float)
        self._axis_weights = self.weights[1:4]
        self._use_axes = bool(np.any(self._axis_weights > 0))

    def costs(self, positions: np.ndarray, quats: np.ndarray) -> np.ndarray:
        """Costs (m, n) from each of m poses to each of the n grasps."""
        w = self.weights
        d = self.grasp_positions[None, :, :] - positions[:, None, :]
        if w[0] > 0 or w[4] > 0 or w[6] > 0:
            lengths = np.sqrt(np.einsum("mnk,mnk->mn", d, d))
            cost = w[0] * lengths
        else:
            cost = np.zeros(d.shape[:2])
        if w[4] > 0:
            z0 = np.broadcast_to(positions[:, 2:3], cost.shape)
            z1 = np.broadcast_to(self.grasp_positions[None, :, 2], cost.shape)
            cost += w[4] * lengths * _mean_lowness(z0, z1)
        if self._use_axes:
            cost += np.abs(d) @ self._axis_weights
        if w[5] > 0:
            dots = np.abs(quats @ self.grasp_quats.T)
            cost += w[5] * 2.0 * np.arccos(np.minimum(1.0, dots))
        if w[6] > 0:
            cost += w[6] * np.maximum(0.0, np.abs(d).sum(axis=2) - lengths)
        return cost
