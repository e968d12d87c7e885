"""The trajectory optimiser wired to a PyBullet world: the Panda's model, the scene's field
(without the goal object, which the hand must reach into), and a goal's grasps as a goal set.
"""

from __future__ import annotations

import functools

import numpy as np

from learners.chomp import Chomp, ChompSettings, GraspSet, Plan, PlanningError, RobotModel
from learners.geometry import quat_from_matrix
from learners.policy import (
    TwistLimits,
    approach_target,
    closest_grasp,
    straight_line_prediction,
    twist_toward,
)
from learners.sdf import BoxField
from sim.panda import GRASP_LINK, panda_chain, panda_spheres
from sim.sdf import scene_field
from sim.world import REST_POSTURE, World

NEIGHBOURS = 3  # spheres on links this close in the chain may touch


@functools.cache
def panda_model() -> RobotModel:
    """The Panda's chain and spheres, and the sphere pairs that must keep apart: on links
    more than NEIGHBOURS apart and clear of each other in the rest posture (the spheres are
    generous, so some pairs of a folded wrist always overlap; those are left out)."""
    chain = panda_chain()
    spheres = panda_spheres()
    points, _ = chain.points(REST_POSTURE[None], spheres.links, spheres.centers, jacobians=False)
    pairs = []
    for a in range(len(spheres)):
        for b in range(a + 1, len(spheres)):
            if abs(int(spheres.links[a]) - int(spheres.links[b])) <= NEIGHBOURS:
                continue
            gap = np.linalg.norm(points[0, a] - points[0, b]) - spheres.radii[a] - spheres.radii[b]
            if gap > 0:
                pairs.append((a, b))
    return RobotModel(
        chain,
        spheres.links,
        spheres.centers,
        spheres.radii,
        np.array(pairs, dtype=int).reshape(-1, 2),
        chain.link(GRASP_LINK),
    )


def scene_boxes(world: World, leave_out: int | None = None) -> BoxField:
    """The field of the table, the walls and every object but `leave_out` (an index into
    world.scene.objects)."""
    full = scene_field(world)
    if leave_out is None:
        return full
    center = world.scene.objects[leave_out].box.center
    keep = np.linalg.norm(full.centers - center, axis=1) > 1e-6
    return BoxField(full.centers[keep], full.rotations[keep], full.half_extents[keep])


def goal_set(world: World, goal: int) -> GraspSet:
    grasps = world.scene.objects[goal].grasps
    return GraspSet(
        np.array([g.position for g in grasps]), np.array([g.orientation for g in grasps])
    )


def planner(world: World, goal: int, settings: ChompSettings | None = None) -> Chomp:
    """CHOMP for reaching `goal` in this world (its object left out of the field)."""
    return Chomp(panda_model(), scene_boxes(world, leave_out=goal), settings or ChompSettings())


LOOKAHEAD = 16  # waypoints ahead of the nearest: where P heads (chosen on seed 1, docs/science.md)
NEAR_PREGRASP = 0.06  # m: from here in, P is the straight line to the user's grasp
REPLAN_TICKS = 10  # a warm replan every this many ticks (10 Hz at the control rate)


class PlannedPrediction:
    """The robot's P from the optimiser: the twist toward a point a few waypoints ahead on
    the optimised trajectory to the predicted goal (replacing learners.policy's straight
    line). One plan per goal, warm-replanned from the arm's joints every REPLAN_TICKS calls;
    once the hand is in the goal's approach, or where no plan can be made (the arm pushed
    into an obstacle's margin), the straight-line P."""

    def __init__(self, world: World, limits: TwistLimits | None = None):
        self.world = world
        self.limits = limits or TwistLimits()
        self.plans: dict[int, tuple[Chomp, GraspSet, Plan | None, int]] = {}
        self.calls = 0
        self.failures = 0

    def reset(self) -> None:
        self.plans.clear()

    def __call__(self, goal: int, position: np.ndarray, orientation: np.ndarray) -> np.ndarray:
        self.calls += 1
        grasp = closest_grasp(self.world.goal_set, goal, position, orientation)
        straight = straight_line_prediction(position, orientation, grasp, self.limits)
        near = np.linalg.norm(position - grasp.pregrasp) < NEAR_PREGRASP
        if near or approach_target(position, grasp) is grasp.position:
            return straight
        joints = self.world.joint_positions()
        plan = self._plan(goal, joints)
        if plan is None:
            return straight
        path = plan.trajectory
        nearest = int(np.argmin(np.linalg.norm(path - joints, axis=1)))
        target = path[min(nearest + LOOKAHEAD, len(path) - 1)]
        frames, _, _ = panda_model().chain.frames(target[None])
        tool = frames[0, panda_model().tool_link]
        twist = twist_toward(
            position, orientation, tool[:3, 3], quat_from_matrix(tool[:3, :3]), self.limits
        )
        # The way from the plan; the turn toward the grasp the user is turning to (the plan
        # may end on another grasp of the goal set, and the two would fight at the end).
        twist[3:] = straight[3:]
        return twist

    def _plan(self, goal: int, joints: np.ndarray) -> Plan | None:
        entry = self.plans.get(goal)
        if entry is None:
            entry = (planner(self.world, goal), goal_set(self.world, goal), None, -REPLAN_TICKS)
        chomp, goals, plan, planned_at = entry
        if plan is None or self.calls - planned_at >= REPLAN_TICKS:
            try:
                plan = (
                    chomp.plan(joints, goals) if plan is None else chomp.replan(joints, goals, plan)
                )
            except PlanningError:
                self.failures += 1
                plan = None
            planned_at = self.calls
        self.plans[goal] = (chomp, goals, plan, planned_at)
        return plan
