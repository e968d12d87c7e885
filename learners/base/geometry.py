"""Small rotation helpers on unit quaternions in PyBullet's (x, y, z, w) order.

Written with plain floats and numpy on purpose: the per-tick loop calls them on single
quaternions, where scipy's Rotation costs more in overhead than the arithmetic itself.
"""

from __future__ import annotations

import math

import numpy as np


def quat_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product a * b (apply b first, then a)."""
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return np.array(
        [
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz,
        ]
    )


def quat_from_rotvec(rotvec: np.ndarray) -> np.ndarray:
    """Quaternion of a rotation by |rotvec| radians about rotvec's direction."""
    angle = math.sqrt(rotvec[0] ** 2 + rotvec[1] ** 2 + rotvec[2] ** 2)
    if angle < 1e-12:
        return np.array([0.5 * rotvec[0], 0.5 * rotvec[1], 0.5 * rotvec[2], 1.0]) / math.sqrt(
            1.0 + 0.25 * angle * angle
        )
    s = math.sin(0.5 * angle) / angle
    return np.array([rotvec[0] * s, rotvec[1] * s, rotvec[2] * s, math.cos(0.5 * angle)])


def integrate_angular_velocity(q: np.ndarray, omega: np.ndarray, dt: float) -> np.ndarray:
    """Orientation after turning at world-frame angular velocity omega for dt seconds."""
    out = quat_multiply(quat_from_rotvec(np.asarray(omega) * dt), q)
    return out / np.linalg.norm(out)


def rotation_error(current: np.ndarray, target: np.ndarray) -> np.ndarray:
    """World-frame rotation vector that turns `current` into `target`.

    Plain float arithmetic: this runs every tick, where numpy's per-call cost dominates.
    """
    ax, ay, az, aw = (float(v) for v in target)
    bx, by, bz, bw = -float(current[0]), -float(current[1]), -float(current[2]), float(current[3])
    x = aw * bx + ax * bw + ay * bz - az * by
    y = aw * by - ax * bz + ay * bw + az * bx
    z = aw * bz + ax * by - ay * bx + az * bw
    w = aw * bw - ax * bx - ay * by - az * bz
    if w < 0:
        x, y, z, w = -x, -y, -z, -w
    sin_half = math.sqrt(x * x + y * y + z * z)
    if sin_half < 1e-12:
        return np.array([2.0 * x, 2.0 * y, 2.0 * z])
    scale = 2.0 * math.atan2(sin_half, w) / sin_half
    return np.array([x * scale, y * scale, z * scale])


_CONJUGATE_INDEX = np.array([[3, 2, 1, 0], [2, 3, 0, 1], [1, 0, 3, 2], [0, 1, 2, 3]])
_CONJUGATE_SIGN = np.array(
    [[1.0, 1.0, -1.0, 1.0], [-1.0, 1.0, 1.0, 1.0], [1.0, -1.0, 1.0, 1.0], [-1.0, -1.0, -1.0, 1.0]]
)


def error_quats(current: np.ndarray, targets: np.ndarray) -> np.ndarray:
    """The quaternions (n, 4) that turn `current` into each row of `targets`, w >= 0: one
    matrix product (target * conj(current) is linear in the target)."""
    out = targets @ (_CONJUGATE_SIGN * np.asarray(current, dtype=float)[_CONJUGATE_INDEX])
    out *= np.copysign(1.0, out[:, 3:])
    return out


def rotation_errors(current: np.ndarray, targets: np.ndarray) -> np.ndarray:
    """`rotation_error` from one orientation to each row of `targets` (n, 4): (n, 3)."""
    turns = error_quats(current, targets)
    sin_half = np.linalg.norm(turns[:, :3], axis=1)
    small = sin_half < 1e-12
    scale = np.where(
        small, 2.0, 2.0 * np.arctan2(sin_half, turns[:, 3]) / np.where(small, 1.0, sin_half)
    )
    return turns[:, :3] * scale[:, None]


def quat_angle(a: np.ndarray, b: np.ndarray) -> float:
    """Geodesic angle between two orientations, in [0, pi]."""
    dot = abs(float(np.dot(a, b)))
    return 2.0 * math.acos(min(1.0, dot))


def quat_angles(q: np.ndarray, many: np.ndarray) -> np.ndarray:
    """Geodesic angles between q and each row of `many` (n, 4)."""
    return 2.0 * np.arccos(np.minimum(1.0, np.abs(many @ q)))


def quat_from_matrix(m: np.ndarray) -> np.ndarray:
    """Quaternion (x, y, z, w) of a proper rotation matrix."""
    trace = m[0, 0] + m[1, 1] + m[2, 2]
    if trace > 0:
        s = 2.0 * math.sqrt(trace + 1.0)
        q = [(m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, 0.25 * s]
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
        q = [0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s, (m[2, 1] - m[1, 2]) / s]
    elif m[1, 1] > m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
        q = [(m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s, (m[0, 2] - m[2, 0]) / s]
    else:
        s = 2.0 * math.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
        q = [(m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s, (m[1, 0] - m[0, 1]) / s]
    out = np.array(q)
    return out / np.linalg.norm(out)


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    x, y, z, w = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def hand_orientation(approach: np.ndarray, closing: np.ndarray) -> np.ndarray:
    """Gripper orientation whose z axis is `approach` and whose fingers close along `closing`.

    The Panda hand's z axis points from the palm through the fingertips and its fingers open
    along its y axis; `closing` is projected to be orthogonal to `approach`.
    """
    z = np.asarray(approach, dtype=float)
    z = z / np.linalg.norm(z)
    y = np.asarray(closing, dtype=float) - np.dot(closing, z) * z
    y = y / np.linalg.norm(y)
    x = np.cross(y, z)
    return quat_from_matrix(np.column_stack([x, y, z]))
