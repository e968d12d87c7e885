"""The robot's P along motion this user reads early: the legible motion for their observer
model (learners/legibility/legible.py), in place of the optimiser's plan
(learners/assist/optimised.py), behind the same interface.

Once a goal is predicted, its legible motion is made from where the grasp point is then
(the observer reads the motion from there on), once per goal and episode. P heads a few
samples ahead of the nearest one on its path, as the optimised P does on its plan, and
tilts the hand's approach axis as the motion does at that sample (the turn about the
vertical is the straight-line P's, toward the user's grasp). From NEAR_END of path left,
inside the goal's approach, or while there is no motion (none made yet, or none that keeps
its clearance), P is the straight line.

What it does not carry: the motion's gripper opening (a command is a twist; the fingers
stay open until the user closes them), and the arm's clearance (the motion keeps the grasp
point clear of the boxes; the optimised P is the one that plans the arm around obstacles).
"""

from __future__ import annotations

import functools

import numpy as np

from learners.assist.optimised import InlinePlans, PlanSource
from learners.assist.policy import (
    TwistLimits,
    along_path,
    approach_target,
    closest_grasp,
    path_left,
    straight_line_p,
    twist_toward,
)
from learners.base.geometry import quat_from_rotvec, quat_multiply
from learners.base.scene import Scene
from learners.legibility.observer import DOWN, Layout, Snippet, Theta, layout_of
from learners.motion.sdf import geometry_field

LOOKAHEAD = 3  # samples ahead of the nearest (of learners/legibility/legible.py SAMPLES = 41)
NEAR_END = 0.12  # m of the motion's path left: from here in, P is the straight line


def legible_motion(
    theta: Theta, scene: Scene, goal: int, start: np.ndarray, previous: Snippet | None
) -> Snippet | None:
    """The most legible motion for observer `theta` from grasp point `start` to `goal`;
    None where it cannot keep its clearance. (A solver for a PlanSource: `previous` is not
    needed, a motion is made once per goal and episode.)"""
    from learners.legibility.legible import (  # torch: only a legible session loads it
        CLEARANCE,
        generate,
    )

    seen = layout_of(scene)
    layout = Layout(np.asarray(start, dtype=float), seen.goals, seen.widths)
    motion = generate(layout, goal, theta, geometry_field(scene, leave_out=goal))
    return motion.snippet if motion.clearance >= CLEARANCE - 1e-3 else None


def tilted(orientation: np.ndarray, approach: np.ndarray) -> np.ndarray:
    """`orientation` with its approach axis tilted from straight down to `approach`."""
    axis = np.cross(DOWN, approach)
    sine = float(np.linalg.norm(axis))
    if sine < 1e-9:
        return orientation
    angle = float(np.arctan2(sine, float(DOWN @ approach)))
    return quat_multiply(quat_from_rotvec(axis * (angle / sine)), orientation)


class LegibleP:
    """P along the legible motion to the predicted goal (module docstring)."""

    def __init__(
        self,
        scene: Scene,
        theta: Theta,
        limits: TwistLimits | None = None,
        motions: PlanSource | None = None,
    ):
        self.goals = scene.goal_set()
        self.limits = limits or TwistLimits()
        self.motions = motions or InlinePlans(scene, functools.partial(legible_motion, theta))
        self._asked: set[int] = set()
        self._path_of: Snippet | None = None
        self._remaining = np.zeros(0)

    def reset(self) -> None:
        self.motions.reset()
        self._asked.clear()

    def close(self) -> None:
        self.motions.close()

    def counters(self) -> dict[str, int]:
        return {"motions": self.motions.made, "motion_failures": self.motions.failures}

    def __call__(
        self, goal: int, position: np.ndarray, orientation: np.ndarray, joints: np.ndarray | None
    ) -> np.ndarray:
        grasp = closest_grasp(self.goals, goal, position, orientation)
        straight = straight_line_p(position, orientation, grasp, self.limits)
        if approach_target(position, grasp) is grasp.position:
            return straight
        if goal not in self._asked:  # from where the hand is when the goal is first predicted
            self._asked.add(goal)
            self.motions.request(goal, np.asarray(position, dtype=float))
        motion = self.motions.latest(goal)
        if motion is None:
            return straight
        if self._path_of is not motion:
            self._path_of, self._remaining = motion, path_left(motion.positions)
        remaining = self._remaining
        linear, nearest, ahead = along_path(
            position, motion.positions, remaining, LOOKAHEAD, self.limits
        )
        if remaining[nearest] < NEAR_END:
            return straight
        twist = straight.copy()
        if linear is not None:
            twist[:3] = linear
        # Toward the user's grasp, its approach axis tilted as the motion's is up ahead.
        target = tilted(grasp.orientation, motion.approach[ahead])
        twist[3:] = twist_toward(position, orientation, position, target, self.limits)[3:]
        return twist
