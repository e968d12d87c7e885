"""A hand motion played by the arm: the joints that put the grasp point and the hand's
rotation where the motion says, sample by sample (damped least squares within the joint
limits; the fingers' closing axis turning evenly to the grasp's, the approach axis tilted as
the motion says), the hand motion those joints really make (forward kinematics), and the
arm's clearance on its collision spheres (learners/motion/chomp.py RobotModel). Numpy only, so a
service that plays motions needs no torch.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from learners.base.geometry import quat_to_matrix
from learners.base.scene import Scene
from learners.legibility.observer import DOWN, Snippet
from learners.motion.chomp import RobotModel
from learners.motion.sdf import BoxField


@dataclass(frozen=True)
class JointMotion:
    """A hand motion as the arm plays it: the joints at every sample, the hand snippet they
    give (forward kinematics), how far that strays from the motion asked for, and the arm's
    clearance (its collision spheres against the scene without the goal)."""

    joints: np.ndarray  # (K, dof)
    snippet: Snippet
    tracking_error: float  # m, the largest
    clearance: float  # m


def _yaw(rotation: np.ndarray) -> float:
    return math.atan2(rotation[1, 1], rotation[0, 1])  # the fingers' closing axis in the plane


def _about(axis: np.ndarray, angle: float) -> np.ndarray:
    """The rotation by `angle` about a unit `axis` (Rodrigues)."""
    x, y, z = axis
    k = np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
    return np.eye(3) + math.sin(angle) * k + (1.0 - math.cos(angle)) * k @ k


def end_rotation(scene: Scene, goal: int) -> np.ndarray:
    """The rotation of the goal's grasp nearest the hand's start rotation: where a played
    motion's hand turns to."""
    start = quat_to_matrix(scene.start_orientation)
    return min(
        (quat_to_matrix(g.orientation) for g in scene.objects[goal].grasps),
        key=lambda rotation: float(np.linalg.norm(rotation - start)),
    )


def hand_rotations(snippet: Snippet, start: np.ndarray, end: np.ndarray) -> np.ndarray:
    """The hand's rotation at every sample: the fingers' closing axis turning evenly from
    the start's to the grasp's about the vertical, then the approach axis tilted from
    down to the snippet's (both are down at the ends)."""
    turn = (_yaw(end) - _yaw(start) + math.pi) % (2 * math.pi) - math.pi
    progress = np.linspace(0.0, 1.0, len(snippet.times))
    out = []
    for s, approach in zip(progress, snippet.approach, strict=True):
        rotation = _about(np.array([0.0, 0.0, 1.0]), turn * s) @ start
        axis = np.cross(DOWN, approach)
        sine = float(np.linalg.norm(axis))
        if sine > 1e-9:
            angle = math.atan2(sine, float(DOWN @ approach))
            rotation = _about(axis / sine, angle) @ rotation
        out.append(rotation)
    return np.array(out)


def reach(
    model: RobotModel,
    joints: np.ndarray,
    position: np.ndarray,
    rotation: np.ndarray,
    iterations: int = 20,
    within: tuple[np.ndarray, np.ndarray] | None = None,
) -> np.ndarray:
    """Joints near `joints` that put the grasp point at `position` with the hand at
    `rotation` (damped least squares within the joint limits, and within the bounds
    `within` where given: near the wrist's singularity the least squares would spin joints
    5 and 7 against each other, which moves the hand not at all)."""
    chain = model.chain
    q = np.asarray(joints, dtype=float).copy()
    lower, upper = chain.lower, chain.upper
    if within is not None:
        lower, upper = np.maximum(lower, within[0]), np.minimum(upper, within[1])
    for _ in range(iterations):
        frames, axes, origins = chain.frames(q[None])
        tool = frames[0, model.tool_link]
        moved = chain.moves[model.tool_link]
        jac = np.vstack([np.cross(axes[0], tool[:3, 3] - origins[0]).T * moved, axes[0].T * moved])
        error = np.concatenate(
            [position - tool[:3, 3], 0.5 * np.sum(np.cross(tool[:3, :3].T, rotation.T), 0)]
        )
        if np.linalg.norm(error[:3]) < 1e-5 and np.linalg.norm(error[3:]) < 1e-4:
            break
        step = jac.T @ np.linalg.solve(jac @ jac.T + 1e-4 * np.eye(6), error)
        q = np.clip(q + step, lower, upper)
    return q


def track(
    model: RobotModel,
    start_joints: np.ndarray,
    snippet: Snippet,
    rotations: np.ndarray,
    field: BoxField,
    iterations: int = 20,
    velocity: np.ndarray | None = None,
) -> JointMotion:
    """The joints that put the grasp point and the hand's rotation where the snippet says,
    sample by sample from the start (damped least squares within the joint limits, and
    within the joints' `velocity` limits between samples where given: the hand then lags
    where the path asks more of a joint, and the motion is what the joints make)."""
    chain = model.chain
    joints = [np.asarray(start_joints, dtype=float).copy()]
    steps = np.diff(snippet.times)
    for k, (position, rotation) in enumerate(
        zip(snippet.positions[1:], rotations[1:], strict=True)
    ):
        here = joints[-1]
        within = (
            None if velocity is None else (here - velocity * steps[k], here + velocity * steps[k])
        )
        joints.append(reach(model, here, position, rotation, iterations, within))
    joints = np.array(joints)
    frames, _, _ = chain.frames(joints)
    tool = frames[:, model.tool_link]
    played = Snippet(snippet.times, tool[:, :3, 3], tool[:, :3, 2], snippet.aperture)
    spheres, _ = chain.points(joints, model.sphere_links, model.sphere_centers, jacobians=False)
    distance, _ = field.distance(spheres.reshape(-1, 3))
    clearance = distance.reshape(len(joints), -1) - model.sphere_radii[None]
    return JointMotion(
        joints,
        played,
        float(np.max(np.linalg.norm(played.positions - snippet.positions, axis=1))),
        float(clearance[1:].min()),
    )
