import math

import numpy as np
import pytest

from learners.assist.effort import at_a_grasp, demo_effort, effort
from learners.base.geometry import hand_orientation
from learners.base.goals import Goal, GoalSet, Grasp

DOWN = np.array([0.0, 0.0, -1.0])
HAND = hand_orientation(DOWN, np.array([0.0, -1.0, 0.0]))


def test_each_figure_by_hand():
    dt = np.full(4, 0.01)
    user = np.zeros((4, 6))
    user[0, :3] = [0.1, 0.0, 0.0]  # tick 1 idle, tick 3 idle but at the goal
    user[2, :3] = [0.0, 0.1, 0.0]
    robot = np.zeros((4, 6))
    robot[0, :3] = [0.0, 0.1, 0.0]  # the robot adds a perpendicular 0.1: 45 degrees off
    robot[1, :3] = [0.05, 0.0, 0.0]  # the robot moves the hand while the user rests
    command = user + robot
    out = effort(dt, user, command, np.zeros(4), robot, np.array([False, False, False, True]))
    assert out["input_integral"] == pytest.approx(0.2 * 0.01)
    assert out["idle_s"] == pytest.approx(0.01)  # tick 1 only: tick 3 was at the goal
    assert out["disagreement_rad"] == pytest.approx((math.pi / 4 + 0.0) / 2)
    # robot: 0.1 + 0.05 of motion; the user's part: 0.1 + 0.1
    assert out["robot_share"] == pytest.approx(0.15 / 0.35)


def test_a_blended_demo_without_robot_twist_is_alpha_p():
    user = np.array([[0.1, 0.0, 0.0, 0, 0, 0]])
    p = np.array([[0.0, 0.2, 0.0, 0, 0, 0]])
    alpha = np.array([0.25])
    command = (1 - alpha[:, None]) * user + alpha[:, None] * p
    out = effort(np.array([0.01]), user, command, alpha, None, np.array([False]))
    mine, theirs = 0.25 * 0.2, 0.75 * 0.1
    assert out["robot_share"] == pytest.approx(mine / (mine + theirs))


def test_at_a_grasp_within_2_cm_and_15_degrees():
    goals = GoalSet([Goal("o", (Grasp(np.array([0.5, 0.0, 0.05]), HAND, DOWN),))])
    turned = hand_orientation(DOWN, np.array([np.sin(0.4), -np.cos(0.4), 0.0]))  # 23 degrees
    positions = np.array([[0.5, 0.0, 0.06], [0.5, 0.03, 0.05], [0.5, 0.0, 0.05]])
    quats = np.array([HAND, HAND, turned])
    assert at_a_grasp(goals, positions, quats).tolist() == [True, False, False]


def test_an_empty_demo_cost_nothing():
    goals = GoalSet([Goal("o", (Grasp(np.array([0.5, 0.0, 0.05]), HAND, DOWN),))])
    assert set(demo_effort({"ticks": 0}, goals).values()) == {0.0}
