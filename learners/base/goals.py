"""Goals found at run time: each object offers a set of grasp poses.

A goal's cost-to-go is the minimum over its grasps, so the arrays here are laid out grasp by
grasp with the index of the first grasp of each goal, ready for `np.minimum.reduceat`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from learners.base.geometry import quat_angle

PREGRASP_DISTANCE = 0.10
SUCCESS_DISTANCE = 0.02
SUCCESS_ANGLE = math.radians(15.0)


@dataclass(frozen=True)
class Grasp:
    """A grasp-point pose: where the point between the fingertips must be, the hand's
    orientation there, and the direction the hand moves in for the last stretch."""

    position: np.ndarray
    orientation: np.ndarray
    approach: np.ndarray

    @property
    def pregrasp(self) -> np.ndarray:
        """Standoff pose back along the approach, from which the hand moves straight in."""
        return self.position - PREGRASP_DISTANCE * self.approach


@dataclass(frozen=True)
class Goal:
    name: str
    grasps: tuple[Grasp, ...]


class GoalSet:
    """The goals of one scene as flat grasp arrays."""

    def __init__(self, goals: list[Goal] | tuple[Goal, ...]):
        goals = tuple(goals)
        if not goals:
            raise ValueError("a goal set needs at least one goal")
        for goal in goals:
            if not goal.grasps:
                raise ValueError(f"goal {goal.name!r} has no grasps")
        self.goals = goals
        self.names = tuple(g.name for g in goals)
        self.positions = np.array([gr.position for g in goals for gr in g.grasps], dtype=float)
        self.quats = np.array([gr.orientation for g in goals for gr in g.grasps], dtype=float)
        if not (np.all(np.isfinite(self.positions)) and np.all(np.isfinite(self.quats))):
            raise ValueError("grasp poses must be finite")
        counts = [len(g.grasps) for g in goals]
        self.starts = np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.intp)

    def __len__(self) -> int:
        return len(self.goals)

    def per_goal_min(self, grasp_costs: np.ndarray) -> np.ndarray:
        """Minimum over each goal's grasps of costs laid out (..., n_grasps)."""
        return np.minimum.reduceat(grasp_costs, self.starts, axis=-1)

    def grasp(self, goal: int, index_in_goal: int) -> Grasp:
        return self.goals[goal].grasps[index_in_goal]


def grasped_goal(goals: GoalSet, position: np.ndarray, orientation: np.ndarray) -> int | None:
    """The goal with a grasp within 2 cm and 15 degrees of the hand's pose, if any: closing
    the gripper there takes that object."""
    for index, goal in enumerate(goals.goals):
        for grasp in goal.grasps:
            if (
                np.linalg.norm(position - grasp.position) <= SUCCESS_DISTANCE
                and quat_angle(orientation, grasp.orientation) <= SUCCESS_ANGLE
            ):
                return index
    return None
