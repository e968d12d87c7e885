"""Forward kinematics of a serial arm in numpy, vectorised over many configurations: what a
trajectory optimiser needs for every waypoint at once (link frames, and the positions and
Jacobians of points fixed on the links, such as collision spheres).

Pure numerics: the chain (joint origins, axes, limits) comes from outside (sim/panda.py
reads it from the URDF PyBullet loads), so the optimiser works on any arm described this way.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Joint:
    """A joint from its parent link's frame to its child's: `origin` (4x4) at q = 0, then a
    rotation by q about `axis` (revolute), or nothing (fixed)."""

    name: str
    child: str
    origin: np.ndarray
    axis: np.ndarray | None = None
    lower: float = -np.inf
    upper: float = np.inf

    @property
    def moves(self) -> bool:
        return self.axis is not None


def _skew(axis: np.ndarray) -> np.ndarray:
    x, y, z = axis
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a x b over the last axis, broadcast: np.cross costs more in its checks than in its
    arithmetic on the optimiser's small arrays."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], axis=-1)


class Chain:
    """A serial chain of joints from the base; `dof` of them move."""

    def __init__(self, joints: tuple[Joint, ...] | list[Joint]):
        self.joints = tuple(joints)
        self.links = tuple(j.child for j in self.joints)
        moving = [j for j in self.joints if j.moves]
        self.dof = len(moving)
        self.lower = np.array([j.lower for j in moving])
        self.upper = np.array([j.upper for j in moving])
        # the index of the moving joint each joint is, or -1
        counter, index = 0, []
        for joint in self.joints:
            index.append(counter if joint.moves else -1)
            counter += joint.moves
        self._index = tuple(index)
        # Rodrigues' terms per moving joint: R(q) = I + sin(q) K + (1 - cos(q)) K^2
        self._skews = tuple(_skew(j.axis) if j.moves else None for j in self.joints)
        self._skews2 = tuple(k @ k if k is not None else None for k in self._skews)
        # moves[k, i]: moving joint i comes before link k, so it moves that link
        self.moves = np.zeros((len(self.joints), self.dof), dtype=bool)
        for k in range(len(self.joints)):
            for i in index[: k + 1]:
                if i >= 0:
                    self.moves[k, i] = True

    def link(self, name: str) -> int:
        try:
            return self.links.index(name)
        except ValueError:
            raise ValueError(f"no link {name!r}; the chain has {self.links}") from None

    def frames(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """For N configurations (N, dof): every child link's frame (N, L, 4, 4), and each
        moving joint's axis (N, dof, 3) and origin (N, dof, 3) in the base frame."""
        q = np.atleast_2d(np.asarray(q, dtype=float))
        if q.shape[1] != self.dof:
            raise ValueError(f"configurations need {self.dof} joint values, got {q.shape[1]}")
        n = len(q)
        frames = np.empty((n, len(self.joints), 4, 4))
        axes = np.empty((n, self.dof, 3))
        origins = np.empty((n, self.dof, 3))
        sines, cosines = np.sin(q)[:, :, None, None], 1.0 - np.cos(q)[:, :, None, None]
        frame = np.broadcast_to(np.eye(4), (n, 4, 4))
        for k, joint in enumerate(self.joints):
            frame = frame @ joint.origin
            i = self._index[k]
            if i >= 0:
                rotation = frame[:, :3, :3]
                axes[:, i] = rotation @ joint.axis
                origins[:, i] = frame[:, :3, 3]
                # the turn about the joint's own axis: only the rotation part changes
                turn = self._skews[k] * sines[:, i] + self._skews2[k] * cosines[:, i]
                frame[:, :3, :3] = rotation + rotation @ turn
            frames[:, k] = frame
        return frames, axes, origins

    def points(
        self, q: np.ndarray, links: np.ndarray, local: np.ndarray, jacobians: bool = True
    ) -> tuple[np.ndarray, np.ndarray | None]:
        """Positions (N, P, 3) of P points fixed on links (`links[p]` a link index, `local[p]`
        the point in that link's frame), and their Jacobians (N, P, 3, dof) with respect to q.
        A point moves only with the joints before its link."""
        frames, axes, origins = self.frames(q)
        links = np.asarray(links, dtype=int)
        local = np.asarray(local, dtype=float)
        on = frames[:, links]  # (N, P, 4, 4)
        positions = np.einsum("npij,pj->npi", on[..., :3, :3], local) + on[..., :3, 3]
        if not jacobians:
            return positions, None
        lever = positions[:, :, None, :] - origins[:, None, :, :]  # (N, P, dof, 3)
        jac = cross(axes[:, None, :, :], lever) * self.moves[links][None, :, :, None]
        return positions, np.swapaxes(jac, 2, 3)
