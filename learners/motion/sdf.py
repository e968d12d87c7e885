"""A signed distance field over a union of oriented boxes, exact and with its gradient:
what the trajectory optimiser's obstacle cost reads (positive outside, negative inside).

Tabletop scenes are boxes (the table, the objects, the walls), so the field is computed
exactly from them instead of sampled on a grid: no resolution to choose, no interpolation
error near thin walls, and nothing to store. `geometry_field` builds one from a scene's own
geometry (what a service that knows the scene only from its message has); sim/sdf.py reads
one back from the boxes PyBullet holds, and a test holds the two together.
"""

from __future__ import annotations

import numpy as np

from learners.base.scene import Scene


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
        # Component by component, as (M, B) arrays: numpy's reductions and batched matmuls
        # over an axis of 3 cost more than the arithmetic (this halved the field's time).
        offsets = [p[:, None, k] - self.centers[None, :, k] for k in range(3)]
        rot = self.rotations
        local = [sum(offsets[i] * rot[None, :, i, j] for i in range(3)) for j in range(3)]
        q = [np.abs(local[j]) - self.half_extents[None, :, j] for j in range(3)]
        outside = [np.maximum(qj, 0.0) for qj in q]
        out_norm = np.sqrt(outside[0] ** 2 + outside[1] ** 2 + outside[2] ** 2)
        inside = np.minimum(np.maximum(np.maximum(q[0], q[1]), q[2]), 0.0)
        d = out_norm + inside
        nearest = np.argmin(d, axis=1)
        rows = np.arange(len(p))
        local_n = np.stack([lj[rows, nearest] for lj in local], axis=1)
        q_n = np.stack([qj[rows, nearest] for qj in q], axis=1)
        out_n = np.stack([oj[rows, nearest] for oj in outside], axis=1)
        norm_n = out_norm[rows, nearest]
        sign = np.where(local_n >= 0, 1.0, -1.0)
        grad_local = np.where(
            (norm_n > 0)[:, None],
            sign * out_n / np.maximum(norm_n, 1e-12)[:, None],
            sign * (np.arange(3)[None] == np.argmax(q_n, axis=1)[:, None]),
        )
        rot_n = rot[nearest]
        grad = sum(rot_n[:, :, j] * grad_local[:, j : j + 1] for j in range(3))
        return d[rows, nearest].reshape(shape), grad.reshape(*shape, 3)


_FIELDS: dict[tuple, BoxField] = {}


def geometry_field(scene: Scene, leave_out: int | None = None) -> BoxField:
    """The field of the table, the obstacles and every object of `scene` but `leave_out`
    (an index into scene.objects: the goal, which the hand must reach into), cached per
    scene."""
    boxes = scene.boxes(leave_out)
    centers = np.array([b.center for b in boxes])
    key = (scene.seed, scene.difficulty, leave_out, np.round(centers, 6).tobytes())
    if key not in _FIELDS:
        _FIELDS[key] = BoxField(
            centers,
            np.array([b.rotation() for b in boxes]),
            np.array([b.half_extents for b in boxes]),
        )
    return _FIELDS[key]
