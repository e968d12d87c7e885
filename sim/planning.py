"""The trajectory optimiser wired to a scene: the Panda's model, the scene's field, a goal's
grasps (or their pregrasps) as a goal set, and the robot's P taken from the optimised
trajectory.
"""

from __future__ import annotations

import functools
import logging
import threading
from concurrent.futures import Executor

import numpy as np

from learners.chomp import Chomp, ChompSettings, GraspSet, Plan, PlanningError, RobotModel
from learners.policy import (
    TwistLimits,
    approach_target,
    closest_grasp,
    straight_line_prediction,
)
from learners.sdf import BoxField
from sim.panda import GRASP_LINK, panda_chain, panda_spheres
from sim.scenes import Scene
from sim.sdf import geometry_field, scene_field
from sim.world import REST_POSTURE, World

log = logging.getLogger("assist.planning")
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
    world.scene.objects), as PyBullet holds them."""
    full = scene_field(world)
    if leave_out is None:
        return full
    center = world.scene.objects[leave_out].box.center
    keep = np.linalg.norm(full.centers - center, axis=1) > 1e-6
    return BoxField(full.centers[keep], full.rotations[keep], full.half_extents[keep])


def goal_set(scene: Scene, goal: int, standoff: bool = False) -> GraspSet:
    """The goal's grasps as CHOMP's goal set; `standoff`: their pregrasps instead (the
    poses PREGRASP_DISTANCE back along the approach, from where the hand moves straight in)."""
    grasps = scene.objects[goal].grasps
    positions = [g.pregrasp if standoff else g.position for g in grasps]
    return GraspSet(np.array(positions), np.array([g.orientation for g in grasps]))


def planner(world: World, goal: int, settings: ChompSettings | None = None) -> Chomp:
    """CHOMP for reaching `goal` in this world (its object left out of the field)."""
    return Chomp(panda_model(), scene_boxes(world, leave_out=goal), settings or ChompSettings())


@functools.cache
def _chomp(field: BoxField) -> Chomp:
    return Chomp(panda_model(), field)


def solve(scene: Scene, goal: int, joints: np.ndarray, previous: Plan | None) -> Plan | None:
    """PlannedPrediction's plan (or, from `previous`, replan) to a pregrasp of `goal`, with
    every object in the field; None where no plan can be made. A function of its arguments
    alone, so that it runs the same in this process or in a planner process."""
    chomp, goals = _chomp(geometry_field(scene)), goal_set(scene, goal, standoff=True)
    try:
        if previous is None:
            return chomp.plan(joints, goals)
        return chomp.replan(joints, goals, previous)
    except PlanningError:
        return None


LOOKAHEAD = 16  # waypoints ahead of the nearest: where P heads (chosen on seed 1, docs/science.md)
NEAR_PREGRASP = 0.06  # m: from here in, P is the straight line to the user's grasp
REPLAN_TICKS = 10  # a warm replan every this many ticks (10 Hz at the control rate)


class PlannedPrediction:
    """The robot's P from the optimiser: the twist toward a point a few waypoints ahead on
    the optimised trajectory to the predicted goal (replacing learners.policy's straight
    line). The trajectory ends at a pregrasp of the goal, with the goal object itself in
    the field (planned to the grasp with the object left out, the hand came at a top grasp
    from the side and pressed against the object). One plan per goal, warm-replanned from
    the arm's joints every REPLAN_TICKS calls; once the hand is near the pregrasp or in
    the goal's approach, or while there is no plan (none made yet, or none possible: the
    arm pushed into an obstacle's margin), the straight-line P.

    The field comes from the scene's geometry (sim.sdf.geometry_field), so the assist
    service, which knows the scene from its message, plans what the in-process study does.
    Planning runs inline (no `planner`: deterministic, for the simulated clock) or in the
    background (for the real clock, where a cold plan of ~120 ms cannot hold up the 100 Hz
    inputs; P uses the newest plan there is): a thread of this object hands each request
    to `planner`, an executor. The assist service's executor is a process of its own:
    planning on a thread of the service raised its input latency's p99 from 2 to 8 ms.
    """

    def __init__(
        self, scene: Scene, limits: TwistLimits | None = None, planner: Executor | None = None
    ):
        self.scene = scene
        self.goals = scene.goal_set()
        self.limits = limits or TwistLimits()
        self.planner = planner
        self.plans: dict[int, Plan | None] = {}
        self.calls = 0
        self.made = 0  # plans made (cold or warm)
        self.failures = 0
        self._planned_at: dict[int, int] = {}
        self._path_of: Plan | None = None
        self._path: tuple[np.ndarray, np.ndarray] = (np.zeros((0, 3)), np.zeros(0))
        self._lock = threading.Condition()
        self._generation = 0
        self._wanted: tuple[int, int, np.ndarray] | None = None  # generation, goal, joints
        self._thread: threading.Thread | None = None
        self._closed = False

    def reset(self) -> None:
        """A new episode: the arm is back at its start, and old plans are of no use."""
        with self._lock:
            self._generation += 1
            self.plans.clear()
            self._planned_at.clear()
            self._wanted = None

    def close(self) -> None:
        with self._lock:
            self._closed = True
            self._lock.notify_all()
        if self._thread is not None:
            self._thread.join()

    def __call__(
        self, goal: int, position: np.ndarray, orientation: np.ndarray, joints: np.ndarray
    ) -> np.ndarray:
        self.calls += 1
        grasp = closest_grasp(self.goals, goal, position, orientation)
        straight = straight_line_prediction(position, orientation, grasp, self.limits)
        near = np.linalg.norm(position - grasp.pregrasp) < NEAR_PREGRASP
        if near or approach_target(position, grasp) is grasp.position:
            return straight
        plan = self._plan(goal, np.asarray(joints, dtype=float))
        if plan is None:
            return straight
        hand_path, remaining = self._hand_path(plan)
        # Where the hand is along the plan, in the hand's own space: the arm's posture
        # drifts from the plan's (the user's input, the controller's posture pull), and a
        # joint-space nearest waypoint then lags behind the hand.
        nearest = int(np.argmin(np.linalg.norm(hand_path - position, axis=1)))
        offset = hand_path[min(nearest + LOOKAHEAD, len(hand_path) - 1)] - position
        distance = float(np.linalg.norm(offset))
        twist = straight.copy()
        if distance > 1e-9:
            # Heading from the plan; speed as the straight line's would be for the way left.
            to_go = remaining[nearest] + float(np.linalg.norm(hand_path[nearest] - position))
            speed = min(self.limits.linear_speed, self.limits.linear_gain * to_go)
            twist[:3] = offset * (speed / distance)
        # The turn is the straight-line P's, toward the grasp the user is turning to (the
        # plan may end on another grasp of the goal set, and the two would fight at the end).
        return twist

    def _hand_path(self, plan: Plan) -> tuple[np.ndarray, np.ndarray]:
        """The hand's positions along a plan, and the path length left from each."""
        if self._path_of is not plan:
            model = panda_model()
            frames, _, _ = model.chain.frames(plan.trajectory)
            hand = frames[:, model.tool_link, :3, 3]
            steps = np.linalg.norm(np.diff(hand, axis=0), axis=1)
            remaining = np.concatenate([np.cumsum(steps[::-1])[::-1], [0.0]])
            self._path_of, self._path = plan, (hand, remaining)
        return self._path

    def _solve(self, goal: int, joints: np.ndarray, previous: Plan | None) -> Plan | None:
        if self.planner is None:
            plan = solve(self.scene, goal, joints, previous)
        else:
            plan = self.planner.submit(solve, self.scene, goal, joints, previous).result()
        if plan is None:
            self.failures += 1
        else:
            self.made += 1
        return plan

    def _plan(self, goal: int, joints: np.ndarray) -> Plan | None:
        """The plan P follows now: made or refreshed here (inline), or asked of the
        planner (background) while the newest one it made is used."""
        with self._lock:
            plan = self.plans.get(goal)
            due = self.calls - self._planned_at.get(goal, -REPLAN_TICKS) >= REPLAN_TICKS
            if not due:
                return plan
            self._planned_at[goal] = self.calls
            if self.planner is not None:
                self._wanted = (self._generation, goal, joints.copy())
                self._start_thread()
                self._lock.notify_all()
                return plan
        plan = self._solve(goal, joints, plan)
        self.plans[goal] = plan
        return plan

    def _start_thread(self) -> None:
        if self._thread is None:
            self._thread = threading.Thread(target=self._serve, name="planner", daemon=True)
            self._thread.start()

    def _serve(self) -> None:
        """The thread handing requests to the planner: the newest request wins; a plan
        made for an episode that has since been reset is dropped."""
        while True:
            with self._lock:
                self._lock.wait_for(lambda: self._closed or self._wanted is not None)
                if self._closed:
                    return
                generation, goal, joints = self._wanted
                self._wanted = None
                previous = self.plans.get(goal)
            try:
                plan = self._solve(goal, joints, previous)
            except Exception:  # the planner's process died: P stays the straight line
                log.exception("the planner failed")
                self.failures += 1
                plan = None
            with self._lock:
                if generation == self._generation:
                    self.plans[goal] = plan
