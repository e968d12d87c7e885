import dataclasses

import numpy as np
import pytest

from learners.base.geometry import quat_angle
from learners.base.scene import Box
from protocols.teleop import Observation
from sim.episode import run_episode
from sim.scenes import make_scene
from sim.users import (
    STRATEGIES,
    SimulatedUser,
    WeightedUser,
    sample_true_weights,
    sample_user,
    segment_hits_box,
)
from sim.world import open_world
from tests.helpers import assistant, episode


@pytest.fixture(scope="module", params=["easy", "hard"])
def world(request):
    w = open_world(7, request.param)
    yield w
    w.close()


@pytest.mark.parametrize("strategy", STRATEGIES)
def test_each_strategy_reaches_its_goal_unassisted(world, strategy):
    rng = np.random.default_rng([7, STRATEGIES.index(strategy)])
    for goal in range(min(3, len(world.scene.objects))):
        params = sample_user(strategy, rng)
        result = episode(world, params, goal, "none", seed=goal)
        assert result.success, (strategy, goal, result)
        assert result.time_s < 30


def test_a_user_who_changes_their_mind_still_gets_there(world):
    params = sample_user("direct", np.random.default_rng(1))
    result = episode(world, params, 0, "timid", 3, decoy=1)
    assert result.success
    assert result.frac_correct < 1.0


@pytest.mark.parametrize("mode", ["timid", "aggressive:yield", "hindsight"])
def test_a_user_who_changes_their_mind_takes_control_back_under_either_mode(world, mode):
    """The robot, sure of the decoy, carries the hand there; the user, pushing back
    (counter-steering), gets it to their goal under blending and under hindsight alike."""
    params = sample_user("direct", np.random.default_rng(1))
    result = episode(world, params, 0, mode, 3, decoy=1)
    assert result.success, result
    assert result.frac_correct < 1.0 and result.robot_share > 0.2


def test_unknown_strategy_raises():
    with pytest.raises(ValueError, match="unknown strategy"):
        sample_user("teleport", np.random.default_rng(0))


def test_segment_box_intersection():
    wall = Box("wall", np.array([0.4, 0.0, 0.1]), np.array([0.02, 0.1, 0.1]))
    assert segment_hits_box(np.array([0.2, 0, 0.1]), np.array([0.6, 0, 0.1]), wall, 0.0)
    assert not segment_hits_box(np.array([0.2, 0, 0.4]), np.array([0.6, 0, 0.4]), wall, 0.0)
    assert not segment_hits_box(np.array([0.2, 0.3, 0.1]), np.array([0.6, 0.3, 0.1]), wall, 0.05)


EXPECTED_ROUTES = {
    "direct": ("direct", "over-0.00", "around", "wall"),
    "axis": ("axis", "over-axis"),
    "over": ("over",),
    "around": ("around", "wall"),
}


@pytest.mark.parametrize("strategy", STRATEGIES)
def test_hidden_weights_choose_the_strategys_routes(strategy):
    """Users whose routes come from weights drawn around a strategy take that strategy's
    kind of route past a wall, mostly (a much shorter way round tempts some)."""
    rng = np.random.default_rng([11, STRATEGIES.index(strategy)])
    chosen = []
    for seed in range(12):
        scene = make_scene(seed, "wall")
        weights = sample_true_weights(strategy, rng)
        for goal in range(len(scene.objects)):
            user = WeightedUser(sample_user(strategy, rng), scene, goal, rng, weights)
            user._head_for(goal, scene.start_position, scene.start_orientation)
            chosen.append(user.shape)
            assert np.allclose(user.route[-1], user.grasp.pregrasp)
    typical = np.mean([s.startswith(EXPECTED_ROUTES[strategy]) for s in chosen])
    assert typical >= 0.8, (strategy, chosen)


def test_true_weights_are_non_negative_and_spread_around_the_strategy():
    rng = np.random.default_rng(0)
    draws = np.array([sample_true_weights("over", rng) for _ in range(200)])
    assert np.all(draws >= 0)
    assert np.median(draws[:, 4]) == pytest.approx(3.0, rel=0.1)
    assert draws[:, 4].std() > 0.3
    with pytest.raises(ValueError, match="unknown strategy"):
        sample_true_weights("sideways", rng)


def test_a_weighted_user_gets_past_the_wall_to_the_goal():
    world = open_world(5, "wall")
    try:
        rng = np.random.default_rng(5)
        for strategy, goal in (("over", 0), ("around", 1)):
            weights = sample_true_weights(strategy, rng)
            user = WeightedUser(
                sample_user(strategy, rng), world.scene, goal, rng, weights, world.control_dt
            )
            demo = run_episode(world, assistant(world, "none"), user, max_time=30.0)
            assert demo["outcome"] == "closed" and demo["at_goal"] == goal, user.shape
            assert demo["position"].shape == (demo["ticks"], 3)
            assert np.all(demo["alpha"] == 0)
    finally:
        world.close()


def test_a_user_takes_the_object_at_another_of_its_grasps():
    world = open_world(2, "wall")
    try:
        rng = np.random.default_rng(0)
        goal = next(i for i, o in enumerate(world.scene.objects) if len(o.grasps) > 1)
        user = SimulatedUser(sample_user("direct", rng), world.scene, goal, rng)
        first, other = world.scene.objects[goal].grasps[:2]
        user._head_for(goal, first.position, first.orientation)
        user.grasp, user.stage = first, "approach"
        # the robot has turned the hand onto the other grasp, at the same place
        command = user.act(Observation(10.0, other.position, other.orientation, np.zeros(3)))
        assert command.close
    finally:
        world.close()


def test_a_turn_begun_at_the_cones_edge_survives_a_small_drift():
    """The drift that ends a turn counts from where the turn began: a hand carried into the
    cone 4.8 cm behind the pregrasp and then nudged 0.5 cm out of it is still being turned
    (counted from the pregrasp, it would flip between steering and turning for good)."""
    world = open_world(2, "wall")
    try:
        rng = np.random.default_rng(0)
        params = dataclasses.replace(sample_user("direct", rng), hesitation_rate=0.0)
        user = SimulatedUser(params, world.scene, 0, rng)
        grasp = world.scene.objects[0].grasps[0]
        start = grasp.pregrasp - 0.048 * grasp.approach  # inside: 0.148 m back along it
        nudged = start - 0.005 * grasp.approach  # outside: the cone ends 0.15 m back
        far = np.array([0.0, 0.0, 0.0, 1.0])
        if quat_angle(far, grasp.orientation) < 0.5:
            far = np.array([1.0, 0.0, 0.0, 0.0])
        user._head_for(0, start, far)
        user.grasp, user.route = grasp, [grasp.pregrasp]
        user.act(Observation(0.0, start, far, np.zeros(3)))
        assert user.stage == "turn"
        turning = user.act(Observation(5.0, nudged, far, np.zeros(3)))  # the mode switch done
        assert user.stage == "turn"
        assert np.linalg.norm(turning.twist[3:]) > 0
    finally:
        world.close()
