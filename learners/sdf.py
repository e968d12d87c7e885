"""A signed distance field over a union of oriented boxes, exact and with its gradient:
what the trajectory optimiser's obstacle cost reads (positive outside, negative inside).

Tabletop scenes are boxes (the table, the objects, the walls), so the field is computed
exactly from them instead of sampled on a grid: no resolution to choose, no interpolation
error near thin walls, and nothing to store. sim/sdf.py builds one from the boxes of a
PyBullet scene.
"""

from __future__ import annotations

import numpy as np


class BoxField:
    """min over boxes of the box's signed distance, for points (..., 3)."""

    def __init__(self, centers: np.ndarray, rotations: np.ndarray, half_extents: np.ndarray):
        self.centers = np.asarray(centers, dtype=float).reshape(-1, 3)
        self.rotations = np.asarray(rotations, dtype=float).reshape(-1, 3, 3)
        self.half_extents = np.asarray(half_extents, dtype=float).reshape(-1, 3)
        if not (len(self.centers) == len(self.rotations) == len(self.half_extents)):
            raise ValueError("one centre, rotation and half extents per box")
        if np.any(self.half_extents <= 0) or not np.all(np.isfinite(self.centers)):
            raise ValueError("boxes need finite centres and positive half extents")

    def __len__(self) -> int:
        return len(self.centers)

    def distance(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Signed distances (...) and their gradients (..., 3) at points (..., 3)."""
        points = np.asarray(points, dtype=float)
        shape = points.shape[:-1]
        p = points.reshape(-1, 3)
        if len(self) == 0:
            return np.full(shape, np.inf), np.zeros((*shape, 3))
        # each point in each box's frame, R^T (p - c): (M, B, 3), written out as three
        # broadcasts (a batched matmul of 3x3s costs ten times as much in numpy)
        offsets = p[:, None, :] - self.centers[None]
        rot = self.rotations
        local = (
            offsets[..., 0:1] * rot[None, :, 0, :]
            + offsets[..., 1:2] * rot[None, :, 1, :]
            + offsets[..., 2:3] * rot[None, :, 2, :]
        )
        q = np.abs(local) - self.half_extents[None]
        outside = np.maximum(q, 0.0)
        out_norm = np.sqrt(np.einsum("mbi,mbi->mb", outside, outside))
        inside = np.minimum(q.max(axis=-1), 0.0)
        d = out_norm + inside
        nearest = np.argmin(d, axis=1)
        rows = np.arange(len(p))
        local_n, q_n, out_n = local[rows, nearest], q[rows, nearest], outside[rows, nearest]
        norm_n = out_norm[rows, nearest]
        sign = np.where(local_n >= 0, 1.0, -1.0)
        grad_local = np.where(
            (norm_n > 0)[:, None],
            sign * out_n / np.maximum(norm_n, 1e-12)[:, None],
            sign * (np.arange(3)[None] == np.argmax(q_n, axis=1)[:, None]),
        )
        grad = np.einsum("mij,mj->mi", rot[nearest], grad_local)
        return d[rows, nearest].reshape(shape), grad.reshape(*shape, 3)
