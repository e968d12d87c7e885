"""The robot's P from the trajectory optimiser: the twist toward a point a few waypoints
ahead on CHOMP's trajectory (learners/motion/chomp.py) to the predicted goal, in place of the
straight line (learners/assist/assistance.py StraightLineP), behind the same interface.

The trajectory ends at a pregrasp of the goal, with the goal object itself in the field
(planned to the grasp with the object left out, the hand came at a top grasp from the side
and pressed against the object). One plan per goal, warm-replanned from the arm's joints
every REPLAN_TICKS calls; once the hand is near the pregrasp or in the goal's approach, or
while there is no plan (none made yet, or none possible: the arm pushed into an obstacle's
margin), P is the straight line.

Where plans come from is a `PlanSource`: `InlinePlans` makes each one at once on the
caller's thread (deterministic: the simulated clock); the assist service's background
source (services/planner.py) makes them in a planner process, for the real clock, where a
cold plan of ~120 ms cannot hold up the 100 Hz inputs, and P uses the newest plan there is.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, Protocol

import numpy as np

from learners.assist.policy import (
    TwistLimits,
    along_path,
    approach_target,
    closest_grasp,
    path_left,
    straight_line_p,
)
from learners.base.scene import Scene
from learners.motion.chomp import Chomp, GraspSet, Plan, PlanningError, RobotModel
from learners.motion.sdf import BoxField, geometry_field

LOOKAHEAD = 16  # waypoints ahead of the nearest: where P heads (chosen on seed 1, docs/science.md)
NEAR_PREGRASP = 0.06  # m: from here in, P is the straight line to the user's grasp
REPLAN_TICKS = 10  # a warm replan every this many ticks (10 Hz at the control rate)


def grasp_set(scene: Scene, goal: int, standoff: bool = False) -> GraspSet:
    """The goal's grasps as CHOMP's goal set; `standoff`: their pregrasps instead (the
    poses PREGRASP_DISTANCE back along the approach, from where the hand moves straight in)."""
    grasps = scene.objects[goal].grasps
    positions = [g.pregrasp if standoff else g.position for g in grasps]
    return GraspSet(np.array(positions), np.array([g.orientation for g in grasps]))


_PLANNERS: dict[tuple[int, int], tuple[RobotModel, BoxField, Chomp]] = {}


def _chomp(model: RobotModel, field: BoxField) -> Chomp:
    key = (id(model), id(field))
    if key not in _PLANNERS:  # the model and field are kept too, so their ids stay theirs
        _PLANNERS[key] = (model, field, Chomp(model, field))
    return _PLANNERS[key][2]


def solve(
    scene: Scene, model: RobotModel, goal: int, joints: np.ndarray, previous: Plan | None
) -> Plan | None:
    """A plan (or, from `previous`, a replan) to a pregrasp of `goal`, with every object in
    the field; None where no plan can be made. A function of its arguments alone, so that
    it runs the same in this process or in a planner process."""
    chomp, goals = _chomp(model, geometry_field(scene)), grasp_set(scene, goal, standoff=True)
    try:
        if previous is None:
            return chomp.plan(joints, goals)
        return chomp.replan(joints, goals, previous)
    except PlanningError:
        return None


# A plan maker: (scene, goal, start, the last plan to that goal or None) -> a plan, or None
# where none can be made. A P's `start` is its own: the arm's joints for CHOMP's plans.
Solver = Callable[[Scene, int, np.ndarray, Any], Any]


class PlanSource(Protocol):
    """Where a planning P's plans come from (OptimisedP's, learners/assist/legible_p.py's)."""

    made: int  # plans made, cold or warm
    failures: int  # plans asked for that could not be made

    def request(self, goal: int, start: np.ndarray) -> None:
        """A plan to `goal` from `start` is due (warm from the last one to that goal)."""

    def latest(self, goal: int) -> Any:
        """The newest plan to `goal` there is (None: none yet, or none possible)."""

    def reset(self) -> None:
        """A new episode: the old plans are of no use."""

    def close(self) -> None: ...


class InlinePlans:
    """Each plan made at once, on the caller's thread."""

    def __init__(self, scene: Scene, solver: Solver):
        self.scene, self.solver = scene, solver
        self.plans: dict[int, Any] = {}
        self.made = self.failures = 0

    def request(self, goal: int, start: np.ndarray) -> None:
        plan = self.solver(self.scene, goal, start, self.plans.get(goal))
        self.plans[goal] = plan
        if plan is None:
            self.failures += 1
        else:
            self.made += 1

    def latest(self, goal: int) -> Any:
        return self.plans.get(goal)

    def reset(self) -> None:
        self.plans.clear()

    def close(self) -> None:
        pass


class OptimisedP:
    """P along the optimiser's plan to the predicted goal (module docstring)."""

    def __init__(
        self,
        scene: Scene,
        model: RobotModel,
        limits: TwistLimits | None = None,
        plans: PlanSource | None = None,
    ):
        self.goals = scene.goal_set()
        self.model = model
        self.limits = limits or TwistLimits()
        self.plans = plans if plans is not None else InlinePlans(scene, self._solve)
        self.calls = 0
        self._planned_at: dict[int, int] = {}
        self._path_of: Plan | None = None
        self._path: tuple[np.ndarray, np.ndarray] = (np.zeros((0, 3)), np.zeros(0))

    def _solve(self, scene: Scene, goal: int, joints: np.ndarray, previous: Plan | None):
        return solve(scene, self.model, goal, joints, previous)

    def reset(self) -> None:
        self.plans.reset()
        self._planned_at.clear()

    def close(self) -> None:
        self.plans.close()

    def counters(self) -> dict[str, int]:
        return {"plans": self.plans.made, "plan_failures": self.plans.failures}

    def __call__(
        self, goal: int, position: np.ndarray, orientation: np.ndarray, joints: np.ndarray | None
    ) -> np.ndarray:
        self.calls += 1
        grasp = closest_grasp(self.goals, goal, position, orientation)
        straight = straight_line_p(position, orientation, grasp, self.limits)
        near = np.linalg.norm(position - grasp.pregrasp) < NEAR_PREGRASP
        if near or approach_target(position, grasp) is grasp.position:
            return straight
        if joints is None:
            raise ValueError("the optimised P plans from the arm's joints: pass them")
        plan = self._plan(goal, np.asarray(joints, dtype=float))
        if plan is None:
            return straight
        hand_path, remaining = self._hand_path(plan)
        linear, _, _ = along_path(position, hand_path, remaining, LOOKAHEAD, self.limits)
        twist = straight.copy()
        if linear is not None:
            twist[:3] = linear
        # The turn is the straight-line P's, toward the grasp the user is turning to (the
        # plan may end on another grasp of the goal set, and the two would fight at the end).
        return twist

    def _plan(self, goal: int, joints: np.ndarray) -> Plan | None:
        """The plan P follows now, asked for anew every REPLAN_TICKS calls."""
        if self.calls - self._planned_at.get(goal, -REPLAN_TICKS) >= REPLAN_TICKS:
            self._planned_at[goal] = self.calls
            self.plans.request(goal, joints)
        return self.plans.latest(goal)

    def _hand_path(self, plan: Plan) -> tuple[np.ndarray, np.ndarray]:
        """The hand's positions along a plan, and the path length left from each."""
        if self._path_of is not plan:
            frames, _, _ = self.model.chain.frames(plan.trajectory)
            hand = frames[:, self.model.tool_link, :3, 3]
            self._path_of, self._path = plan, (hand, path_left(hand))
        return self._path
