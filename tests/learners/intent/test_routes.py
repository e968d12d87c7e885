import numpy as np
import pytest

from learners.base.geometry import hand_orientation
from learners.base.goals import Goal, GoalSet, Grasp
from learners.base.scene import Box
from learners.costs.candidates import _polyline
from learners.intent.features import DEFAULT_WEIGHTS, N_FEATURES, trajectory_features
from learners.intent.routes import (
    ROTATION,
    RouteCost,
    route_feasible,
    segments_hit,
    shape_names,
    waypoints_of,
)
from sim.scenes import make_scene

DOWN = hand_orientation(np.array([0.0, 0.0, -1.0]), np.array([0.0, -1.0, 0.0]))
TURNED = hand_orientation(np.array([0.0, 0.0, -1.0]), np.array([1.0, 0.0, 0.0]))
WALL = Box("wall", np.array([0.45, 0.0, 0.17]), np.array([0.02, 0.1, 0.17]))


def top_goal(x, y, z=0.05, quats=(DOWN,)) -> Goal:
    return Goal("g", tuple(Grasp(np.array([x, y, z]), q, np.array([0, 0, -1.0])) for q in quats))


def test_route_features_are_the_features_of_the_drawn_route():
    scene = make_scene(3, "wall")
    cost = RouteCost(DEFAULT_WEIGHTS, scene.goal_set(), scene.obstacles)
    start = scene.start_position
    points, f, _ = cost.route_features(start[None], DOWN[None])
    assert points.shape[2] == len(shape_names(1)) == f.shape[2]
    for grasp in range(points.shape[1]):
        for shape in range(points.shape[2]):
            dense = _polyline(waypoints_of(points[0, grasp, shape]))
            expected = trajectory_features(dense, np.tile(DOWN, (len(dense), 1)))
            got = np.delete(f[0, grasp, shape], ROTATION)
            np.testing.assert_allclose(got, np.delete(expected, ROTATION), atol=1e-9)


def test_segment_box_test():
    a = np.array([[0.3, 0.0, 0.2], [0.3, 0.3, 0.2], [0.45, 0.0, 0.2], [0.3, 0.3, 0.2]])
    b = np.array([[0.6, 0.0, 0.2], [0.6, 0.3, 0.2], [0.45, 0.0, 0.2], [0.3, 0.3, 0.2]])
    hit = segments_hit(a, b, WALL, 0.0)
    assert hit.tolist() == [True, False, True, False]  # through, beside, inside, outside
    assert segments_hit(a[1], b[1], WALL, 0.25)  # beside, but within a 25 cm margin


def test_the_cost_is_the_cheapest_clear_route():
    goals = GoalSet([top_goal(0.6, 0.0), top_goal(0.6, 0.3)])
    weights = np.array([1.0, 0.1, 0.2, 0.3, 0.5, 0.1, 0.4])
    cost = RouteCost(weights, goals, (WALL,))
    hands = np.array([[0.3, 0.0, 0.3], [0.3, 0.01, 0.3]])
    quats = np.stack([DOWN, DOWN])
    _, f, feasible = cost.route_features(hands, quats)
    assert not feasible[0, 0, 0] and feasible[0, 1, 0]  # direct: blocked, then clear
    brute = np.where(feasible[:1], f @ weights, np.inf).min(-1)
    np.testing.assert_allclose(cost.costs(hands, quats), brute, rtol=1e-12)


def test_a_wall_makes_the_way_longer_and_open_scenes_go_straight():
    goals = GoalSet([top_goal(0.6, 0.0)])
    hand, quat = np.array([[0.3, 0.0, 0.3]]), DOWN[None]
    pre = goals.goals[0].grasps[0].pregrasp
    straight = np.linalg.norm(pre - hand[0]) + 0.10
    open_cost = RouteCost(DEFAULT_WEIGHTS, goals, ()).costs(hand, quat)[0, 0]
    walled = RouteCost(DEFAULT_WEIGHTS, goals, (WALL,)).costs(hand, quat)[0, 0]
    assert open_cost == pytest.approx(straight)
    assert walled > straight + 0.05


def test_grasps_that_differ_only_in_turning_differ_only_by_it():
    goals = GoalSet([top_goal(0.6, 0.1, quats=(DOWN, TURNED))])
    weights = DEFAULT_WEIGHTS.copy()
    weights[ROTATION] = 0.2
    costs = RouteCost(weights, goals, (WALL,)).costs(np.array([[0.3, 0.0, 0.3]]), DOWN[None])
    assert costs[0, 1] - costs[0, 0] == pytest.approx(0.2 * np.pi / 2, rel=1e-6)


def test_in_the_approach_the_way_is_straight_in():
    goals = GoalSet([top_goal(0.6, 0.0)])
    hand = np.array([[0.6, 0.005, 0.10]])  # 5 cm above the grasp, on the line in
    cost = RouteCost(DEFAULT_WEIGHTS, goals, ()).costs(hand, DOWN[None])
    assert cost[0, 0] == pytest.approx(np.linalg.norm(hand[0] - [0.6, 0.0, 0.05]))


def test_a_hand_inside_a_margin_still_gets_a_finite_cost():
    goals = GoalSet([top_goal(0.6, 0.0)])
    hand = np.array([[0.45, 0.0, 0.36]])  # on top of the wall
    points = RouteCost(DEFAULT_WEIGHTS, goals, (WALL,)).route_features(hand, DOWN[None])[0]
    assert route_feasible(points, (WALL,)).shape == points.shape[:3]
    cost = RouteCost(np.ones(N_FEATURES), goals, (WALL,)).costs(hand, DOWN[None])
    assert np.all(np.isfinite(cost))
