"""One assisted episode in process, and what an episode came to.

`run_episode`: a user (any Teleoperator, protocols/teleop.py) looks at the hand each 100 Hz
tick and gives an input; the Assistant (learners/assist/assistance.py) folds it into its belief,
arbitrates and blends in P; the world executes the blend. Every tick goes into a Recording,
the same recorder the assist service keeps, so an episode in process and one through the
services on the simulated clock are the same demo, tick for tick. The episode ends when the
user closes the gripper, or at the time limit.

`result_of`: what an episode of a user whose goal is known (a simulated one) came to, read
from its demo alike whether it was recorded here or came over the wire.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from learners.assist.assistance import Assistant, Recording
from learners.assist.effort import demo_effort
from learners.base.scene import Scene
from learners.intent.evaluation import settled_fraction
from learners.motion.limits import window_figures
from protocols.pacing import PHYSICS_HZ, CycleTimer
from protocols.teleop import Observation, Teleoperator, UserInput
from sim.panda import panda_limits
from sim.users import SimulatedUser, UserParams

if TYPE_CHECKING:  # the world only to run an episode; results need no simulator
    from sim.world import World


@dataclass(frozen=True)
class EpisodeSpec:
    """One episode of a simulated user: who they are, the goal they reach for, the seed of
    their noise, the decoy they head for first (None: straight for the goal), the robot's
    arbitration, the goal the robot is made to favour for the first part of the way (None:
    its belief as it is; learners/intent/scripted.py), and whether to keep the episode's
    trace for a plot."""

    params: UserParams
    goal: int
    arbitration: str
    noise_seed: int
    decoy: int | None = None
    keep_trace: bool = False
    robot_wrong: int | None = None

    def trial(self) -> dict:
        """The episode as a study's trial (protocols/messages.py TRIAL): its target, and the
        robot made wrong where it is."""
        if self.robot_wrong is None:
            return {"target": self.goal}
        return {"target": self.goal, "wrong": {"goal": self.robot_wrong}}

    def user(self, scene: Scene, dt: float) -> SimulatedUser:
        rng = np.random.default_rng(self.noise_seed)
        return SimulatedUser(self.params, scene, self.goal, rng, dt, decoy=self.decoy)


@dataclass
class Trace:
    """What happened at each tick, and where, kept for plots."""

    time: np.ndarray
    position: np.ndarray
    p_true: np.ndarray
    correct: np.ndarray
    scene: Scene
    goal: int


@dataclass(frozen=True)
class EpisodeResult:
    """What one episode came to, for a user whose goal is known."""

    success: bool  # closed the gripper at a grasp of the goal
    time_s: float
    frac_correct: float  # fraction of ticks at which the predicted goal was the goal
    settled_at: float  # fraction of the motion after which the prediction stayed right
    ticks: int
    closed: bool = True  # the user closed the gripper (False: the time ran out)
    trace: Trace | None = None
    # effort and authority (learners/assist/effort.py)
    input_integral: float = 0.0  # m, the integral of |u| dt
    idle_s: float = 0.0  # s without input while at no goal
    disagreement_rad: float = 0.0  # the mean angle between u and the command
    robot_share: float = 0.0  # of the command's motion, the robot's
    # the arm's joints judged against its limits (learners/motion/limits.py window_figures;
    # empty for a demo that has no joints)
    limits: dict | None = None


def result_of(demo: dict, goal: int, keep_trace: bool = False) -> EpisodeResult:
    """An episode's result from its demo (the wire's `assist.demo/1` body, or
    `run_episode`'s: columns as lists or arrays)."""
    ticks = demo["ticks"]
    if ticks:
        posterior = np.asarray(demo["posterior"], dtype=float).reshape(ticks, -1)
        correct = posterior.argmax(axis=1) == goal
    else:
        posterior, correct = np.zeros((0, goal + 1)), np.zeros(0, dtype=bool)
    trace = None
    scene = Scene.from_dict(demo["scene"])
    if keep_trace:
        positions = np.asarray(demo["position"], dtype=float).reshape(ticks, 3)
        times = np.asarray(demo["time"], dtype=float)
        trace = Trace(times, positions, posterior[:, goal], correct, scene, goal)
    joints = demo.get("joints")
    limits = None
    if joints is not None and ticks:
        # a sample's joints are the physics state at the first physics step at or after its
        # time (a 100 Hz tick over 240 Hz physics: 2 or 3 steps apart)
        physics_time = np.ceil(np.asarray(demo["time"], dtype=float) * PHYSICS_HZ - 1e-6)
        limits = window_figures(
            physics_time / PHYSICS_HZ,
            np.asarray(joints, dtype=float).reshape(ticks, -1),
            panda_limits(),
        )
    return EpisodeResult(
        success=demo["outcome"] == "closed" and demo["at_goal"] == goal,
        time_s=ticks * demo["dt"],
        frac_correct=float(correct.mean()) if ticks else 0.0,
        settled_at=settled_fraction(correct),
        ticks=ticks,
        closed=demo["outcome"] == "closed",
        trace=trace,
        **demo_effort(demo, scene.goal_set()),
        limits=limits,
    )


def run_episode(
    world: World,
    assistant: Assistant,
    user: Teleoperator,
    max_time: float = 40.0,
    realtime: bool = False,
) -> dict:
    """One episode from the start pose; returns its demo: the columns (as arrays), the
    outcome and the scene of the wire's `assist.demo/1`. `realtime` paces the ticks at the
    wall clock, so a person watching the GUI sees the motion at its real speed."""
    world.reset()
    assistant.reset()
    dt = world.control_dt
    recording = Recording(len(assistant.goals))
    pacer = CycleTimer(dt) if realtime else None
    outcome = "ended"  # the time ran out
    for _ in range(round(max_time / dt)):
        if pacer is not None:
            pacer.wait()
        hand = world.hand()
        seen = Observation(
            world.time, hand.position, hand.orientation, hand.linear_velocity, hand.aperture
        )
        command = user.act(seen) or UserInput.still()
        if command.close:
            outcome = "closed"
            break
        user_twist = command.twist
        joints = world.joint_positions()
        step = assistant.step(hand.position, hand.orientation, user_twist, dt, joints)
        recording.add(
            world.time, hand.position, hand.orientation, user_twist, step, joints, hand.aperture
        )
        world.apply(step.twist, close_gripper=False)
    hand = world.hand()
    at_goal = assistant.goal_at(hand.position, hand.orientation) if outcome == "closed" else None
    return {
        **recording.arrays(),
        "outcome": outcome,
        "at_goal": at_goal,
        "ticks": recording.ticks,
        "dt": dt,
        "arbitration": assistant.arbitration.name,
        "scene": world.scene.to_dict(),
    }
