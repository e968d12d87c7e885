"""The assistance tick, written once: user input -> goal posterior (eq. 2) -> confidence ->
alpha -> the robot's P -> the blended command (policy blending),

    a = (1 - alpha) U + alpha P,    alpha = arbitration(confidence(posterior))

and the recorder of an episode's demonstration. Its other mode is hindsight optimisation
(learners/assist/hindsight.py): with a `Hindsight` in place of an arbitration, the tick acts to
lower the expected cost-to-go under the whole posterior instead of blending toward its top
goal, and P is not asked. The in-process episode (sim/episode.py),
the assist service and `assist bench tick` all step an `Assistant`, so the paths agree by
construction.

An Assistant is built from three swappable parts: a predictor (learners/intent/prediction.py), an
arbitration (learners/assist/arbitration.py) and a P policy. A P policy is any callable
`(goal, position, orientation, joints) -> twist` with `reset()`, `close()` and `counters()`:
the straight line here, P from the trajectory optimiser in learners/assist/optimised.py. No caller
asks which one it has. Evidence comes from the user's own twist, never the blended one
(or the robot's assistance would become evidence for its own guess).
"""

from __future__ import annotations

import math
from array import array
from dataclasses import dataclass
from typing import ClassVar, Protocol

import numpy as np

from learners.assist.arbitration import Arbitration, blend
from learners.assist.hindsight import GoalWays, Hindsight
from learners.assist.policy import TwistLimits, closest_grasp, straight_line_p
from learners.base.goals import GoalSet, grasped_goal
from learners.intent.prediction import GoalPredictor
from learners.intent.routes import RouteCost
from learners.intent.scripted import WrongPrediction


class PPolicy(Protocol):
    """The robot's P: the twist it would take toward a goal from where the arm is."""

    def __call__(
        self, goal: int, position: np.ndarray, orientation: np.ndarray, joints: np.ndarray | None
    ) -> np.ndarray: ...

    def reset(self) -> None:
        """A new episode: the arm is back at its start."""

    def close(self) -> None:
        """Let go of whatever the policy holds (threads, planners)."""

    def counters(self) -> dict[str, int]:
        """Figures for a service's stats (plans made, ...)."""


class StraightLineP:
    """P as the straight line to the goal's nearest grasp, by way of its pregrasp."""

    def __init__(self, goals: GoalSet, limits: TwistLimits | None = None):
        self.goals = goals
        self.limits = limits or TwistLimits()

    def __call__(
        self, goal: int, position: np.ndarray, orientation: np.ndarray, joints: np.ndarray | None
    ) -> np.ndarray:
        grasp = closest_grasp(self.goals, goal, position, orientation)
        return straight_line_p(position, orientation, grasp, self.limits)

    def reset(self) -> None:
        pass

    def close(self) -> None:
        pass

    def counters(self) -> dict[str, int]:
        return {}


@dataclass(slots=True)
class AssistStep:
    """One tick's outcome: the command to send, and the belief behind it. (Slots, not
    frozen: a frozen dataclass's __init__ costs more than the rest of a tick's bookkeeping.)"""

    twist: np.ndarray  # the command (vx, vy, vz, wx, wy, wz)
    posterior: np.ndarray  # over the goals, in the scene's object order
    predicted: int  # the most probable goal
    confidence: float  # what arbitration read from the posterior
    # blending: how much of P went into the command; hindsight: the robot's share of the
    # command's linear speed, |robot| / (|robot| + |twist - robot|)
    alpha: float
    robot: np.ndarray  # the robot's part of the command (alpha P; hindsight's assistance)


class Assistant:
    """Predictor, arbitration and P: one assistance tick at a time."""

    def __init__(
        self,
        predictor: GoalPredictor,
        arbitration: Arbitration | Hindsight,
        p_policy: PPolicy,
        limits: TwistLimits | None = None,
    ):
        self.predictor = predictor
        self.arbitration = arbitration
        self.p_policy = p_policy
        self.limits = limits or TwistLimits()  # P's speed cap, which hindsight keeps too
        self._ways: GoalWays | None = None
        # a study's robot-wrong episode (learners/intent/scripted.py); None: the belief as is
        self.script: WrongPrediction | None = None

    @property
    def goals(self) -> GoalSet:
        return self.predictor.goals

    def reset(self) -> None:
        """A new episode: the belief back at the prior, P's plans forgotten."""
        self.predictor.reset()
        self.p_policy.reset()
        if self.script is not None:
            self.script.reset()

    def step(
        self,
        position: np.ndarray,
        orientation: np.ndarray,
        user_twist: np.ndarray,
        dt: float,
        joints: np.ndarray | None = None,
    ) -> AssistStep:
        """Fold the user's twist into the belief (made wrong where a script says so), then
        blend P into it by the confidence, or (hindsight) act for the whole belief. `joints`
        (the arm's, now) are what an optimised P plans from."""
        posterior = self.predictor.update(position, orientation, user_twist[:3], user_twist[3:], dt)
        if self.script is not None:
            posterior = self.script.apply(posterior, position)
        predicted = int(np.argmax(posterior))
        arbitration = self.arbitration
        confidence = arbitration.confidence_of(posterior)
        if isinstance(arbitration, Hindsight):
            ways = self._goal_ways()(position, orientation)
            twist, robot = arbitration.act(ways, posterior, user_twist, self.limits)
            return AssistStep(twist, posterior, predicted, confidence, _share(twist, robot), robot)
        alpha = arbitration.alpha(confidence)
        twist, robot = user_twist, _STILL
        if alpha > 0.0:
            p = self.p_policy(predicted, position, orientation, joints)
            alpha = arbitration.yielded(alpha, user_twist[:3], p[:3])
            twist = blend(user_twist, p, alpha)
            robot = alpha * p
        return AssistStep(twist, posterior, predicted, confidence, alpha, robot)

    def _goal_ways(self) -> GoalWays:
        """The ways to the goals hindsight weighs: along the predictor's routes where it
        knows the obstacles (made again when the predictor is: a new model's)."""
        cost = self.predictor.cost
        routes = cost if isinstance(cost, RouteCost) else None
        ways = self._ways
        if ways is None or ways.goals is not self.goals or ways.routes is not routes:
            self._ways = GoalWays(self.goals, routes)
        return self._ways

    def goal_at(self, position: np.ndarray, orientation: np.ndarray) -> int | None:
        """The goal whose grasp the hand is at (closing the gripper there takes it)."""
        return grasped_goal(self.goals, position, orientation)

    def close(self) -> None:
        self.p_policy.close()


_STILL = np.zeros(6)
_STILL.flags.writeable = False


def _share(twist: np.ndarray, robot: np.ndarray) -> float:
    """The robot's share of a command's linear speed: |robot| / (|robot| + |user's part|)."""
    mine = math.sqrt(float(robot[:3] @ robot[:3]))
    theirs = twist[:3] - robot[:3]
    total = mine + math.sqrt(float(theirs @ theirs))
    return mine / total if total > 0.0 else 0.0


class Recording:
    """A demonstration as it is recorded, one row per assisted tick: flat columns of
    doubles. (Rows of Python lists would be objects the garbage collector scans again and
    again while a long episode grows, and its pauses would show as command latency.)"""

    WIDTHS: ClassVar[dict[str, int]] = {
        "time": 1,
        "position": 3,
        "orientation": 4,
        "user_twist": 6,
        "command_twist": 6,
        "robot_twist": 6,
        "alpha": 1,
        "joints": 7,
        "aperture": 1,
    }

    def __init__(self, goals: int):
        self.widths = {**self.WIDTHS, "posterior": goals}
        self.columns = {name: array("d") for name in self.widths}
        self.ticks = 0

    def add(
        self, time: float, position, orientation, user_twist, step: AssistStep, joints, aperture
    ) -> None:
        """One tick: what the user saw of the hand (and the arm's joints and the fingers'
        opening then), what they asked for, what was sent."""
        columns = self.columns
        columns["time"].append(time)
        columns["position"].extend(position)
        columns["orientation"].extend(orientation)
        columns["user_twist"].extend(user_twist)
        columns["command_twist"].extend(step.twist)
        columns["robot_twist"].extend(step.robot)
        columns["posterior"].extend(step.posterior)
        columns["alpha"].append(step.alpha)
        columns["joints"].extend(joints)
        columns["aperture"].append(aperture)
        self.ticks += 1

    def arrays(self) -> dict[str, np.ndarray]:
        """The columns as arrays, (ticks,) or (ticks, width)."""
        out = {}
        for name, column in self.columns.items():
            values = np.frombuffer(column, dtype=float) if len(column) else np.zeros(0)
            width = self.widths[name]
            out[name] = values.copy() if width == 1 else values.reshape(-1, width).copy()
        return out

    def message(self) -> dict[str, list]:
        """The demo message's columns: vectors of width 1, lists of rows otherwise."""
        out = {}
        for name, column in self.columns.items():
            width = self.widths[name]
            values = column.tolist()
            out[name] = (
                values
                if width == 1
                else [values[i : i + width] for i in range(0, len(values), width)]
            )
        return out
