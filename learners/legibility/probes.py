"""Held-out probe motions (a legibility study's test, docs/study.md): one motion to a goal,
either predictable (the straight line, cues neutral) or legible for an observer model (the
learned posterior sample, as legible P makes it), each as the arm plays it. The legible one
is made in hand space (learners/legibility/legible.py), tracked by the arm
(learners/legibility/playback.py) and then optimised on the joints
(learners/legibility/legible_joints.py), as `assist bench legibility` plays its motions, so a
person is shown what the bench measures.
"""

from __future__ import annotations

import numpy as np

from learners.base.geometry import quat_to_matrix
from learners.base.scene import Scene
from learners.legibility.legible import generate, predictable
from learners.legibility.legible_joints import on_joints
from learners.legibility.observer import Layout, Snippet, Theta
from learners.legibility.playback import end_rotation, hand_rotations, track
from learners.motion.chomp import RobotModel
from learners.motion.sdf import BoxField


def probe_motion(
    robot: RobotModel,
    scene: Scene,
    layout: Layout,
    field: BoxField,
    start_joints: np.ndarray,
    goal: int,
    theta: Theta | None,
    velocity: np.ndarray | None = None,
) -> tuple[np.ndarray, Snippet]:
    """The joints the arm plays and the hand motion they give: legible for `theta`, or
    predictable (theta None). `field` is the scene without the goal; `velocity`: the
    joints' velocity limits, which the tracking holds between samples, as a pool's motions
    are tracked (unheld, a tilted approach past joint 2 at 0 and joint 6 near pi swings
    joints 1 and 3 half a turn, at 3x their limit and more)."""
    made = predictable(layout, goal) if theta is None else generate(layout, goal, theta, field)
    snippet = made if theta is None else made.snippet
    rotations = hand_rotations(
        snippet, quat_to_matrix(scene.start_orientation), end_rotation(scene, goal)
    )
    tracked = track(robot, start_joints, snippet, rotations, field, velocity=velocity)
    if theta is None:
        return tracked.joints, tracked.snippet
    legible = on_joints(robot, layout, goal, theta, field, tracked)
    return legible.joints, legible.snippet
