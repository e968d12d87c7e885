"""The robot's next action P toward a predicted goal: a Cartesian twist to its nearest grasp.

The hand goes first to the grasp's standoff (pregrasp) and only moves in along the approach
once it is inside the approach cone, so it does not sweep the fingers into the object. This is
the straight-line P that a trajectory optimiser replaces later.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from learners.base.geometry import quat_angles, rotation_error
from learners.base.goals import PREGRASP_DISTANCE, GoalSet, Grasp

TURN_COST = 0.05


@dataclass(frozen=True)
class TwistLimits:
    linear_speed: float = 0.20
    linear_gain: float = 2.5
    angular_speed: float = 1.2
    angular_gain: float = 3.0


def closest_grasp(
    goals: GoalSet, goal: int, position: np.ndarray, orientation: np.ndarray
) -> Grasp:
    """The goal's grasp nearest the hand, counting TURN_COST metres per radian the hand must
    turn: grasps of one object often share a position and differ only in orientation."""
    first = goals.starts[goal]
    stop = first + len(goals.goals[goal].grasps)
    offsets = goals.positions[first:stop] - position
    score = np.sqrt(np.einsum("ij,ij->i", offsets, offsets)) + TURN_COST * quat_angles(
        orientation, goals.quats[first:stop]
    )
    return goals.grasp(goal, int(np.argmin(score)))


def approach_target(position: np.ndarray, grasp: Grasp) -> np.ndarray:
    """Where to head now: the grasp itself inside its approach cone, else its pregrasp."""
    back = position - grasp.position
    along = -float(back @ grasp.approach)
    lateral = math.sqrt(max(0.0, float(back @ back) - along * along))
    inside = 0.0 <= along <= PREGRASP_DISTANCE * 1.5 and lateral <= 0.25 * along + 0.01
    return grasp.position if inside else grasp.pregrasp


def twist_toward(
    position: np.ndarray,
    orientation: np.ndarray,
    target_position: np.ndarray,
    target_orientation: np.ndarray,
    limits: TwistLimits,
) -> np.ndarray:
    """Proportional twist (vx, vy, vz, wx, wy, wz) toward a pose, saturated at the limits."""
    twist = np.empty(6)
    linear, angular = twist[:3], twist[3:]
    np.multiply(limits.linear_gain, target_position - position, out=linear)
    speed = math.sqrt(float(linear @ linear))
    if speed > limits.linear_speed:
        linear *= limits.linear_speed / speed
    np.multiply(limits.angular_gain, rotation_error(orientation, target_orientation), out=angular)
    turn = math.sqrt(float(angular @ angular))
    if turn > limits.angular_speed:
        angular *= limits.angular_speed / turn
    return twist


def straight_line_p(
    position: np.ndarray,
    orientation: np.ndarray,
    grasp: Grasp,
    limits: TwistLimits = TwistLimits(),
) -> np.ndarray:
    """P: the twist toward `grasp` by way of its pregrasp."""
    target = approach_target(position, grasp)
    return twist_toward(position, orientation, target, grasp.orientation, limits)


def path_left(points: np.ndarray) -> np.ndarray:
    """The path length left from each of a path's points to its end."""
    steps = np.linalg.norm(np.diff(points, axis=0), axis=1)
    return np.concatenate([np.cumsum(steps[::-1])[::-1], [0.0]])


def along_path(
    position: np.ndarray,
    points: np.ndarray,
    remaining: np.ndarray,
    lookahead: int,
    limits: TwistLimits,
) -> tuple[np.ndarray | None, int, int]:
    """The linear velocity toward the point `lookahead` ahead of the path's point nearest
    the hand, at the speed the straight line would have for the way left (None where the
    hand is at that point); and the nearest point's index and the one it heads for.
    Nearest in the hand's own space: a planning P's arm drifts from its plan's posture."""
    nearest = int(np.argmin(np.linalg.norm(points - position, axis=1)))
    ahead = min(nearest + lookahead, len(points) - 1)
    offset = points[ahead] - position
    distance = float(np.linalg.norm(offset))
    if distance <= 1e-9:
        return None, nearest, ahead
    to_go = remaining[nearest] + float(np.linalg.norm(points[nearest] - position))
    speed = min(limits.linear_speed, limits.linear_gain * to_go)
    return offset * (speed / distance), nearest, ahead
