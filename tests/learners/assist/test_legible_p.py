"""The legible P: assistance along the motion this user reads early."""

from __future__ import annotations

import numpy as np
import pytest

from learners.assist.legible_p import LegibleP, legible_motion, tilted
from learners.assist.optimised import OptimisedP
from learners.assist.policy import closest_grasp, straight_line_p
from learners.base.geometry import quat_to_matrix
from learners.legibility.observer import DOWN, Theta
from sim.policies import p_policy, policy_in_use
from sim.users import sample_user
from sim.world import open_world
from tests.helpers import episode

CUE_READER = Theta(np.array([0.3, 0.35, 0.35]), np.array(15.0), np.array(0.5))


@pytest.fixture(scope="module")
def world():
    world = open_world(1, "legibility", 3)
    yield world
    world.close()


def test_tilted_turns_the_approach_axis_and_nothing_else():
    top = np.array([1.0, 0.0, 0.0, 0.0])  # x by pi: the hand's z axis (approach) points down
    approach = np.array([0.3, 0.0, -1.0]) / np.linalg.norm([0.3, 0.0, -1.0])
    turned = quat_to_matrix(tilted(top, approach))
    np.testing.assert_allclose(turned[:, 2], approach, atol=1e-12)
    np.testing.assert_allclose(quat_to_matrix(top)[:, 2], DOWN, atol=1e-12)
    assert np.array_equal(tilted(top, DOWN), top)


def test_p_follows_the_legible_motion_then_the_straight_line(world):
    scene, hand = world.scene, world.hand()
    goal = 1
    legible = LegibleP(scene, CUE_READER)
    twist = legible(goal, hand.position, hand.orientation, None)
    motion = legible.motions.latest(goal)
    assert motion is not None
    np.testing.assert_allclose(motion.positions[0], hand.position)
    ahead = motion.positions[3] - hand.position
    cosine = twist[:3] @ ahead / (np.linalg.norm(twist[:3]) * np.linalg.norm(ahead))
    assert cosine > 0.999  # heading along the motion
    grasp = closest_grasp(scene.goal_set(), goal, hand.position, hand.orientation)
    assert not np.allclose(twist, straight_line_p(hand.position, hand.orientation, grasp))
    end = motion.positions[-1]  # near the motion's end: the straight line in
    assert np.array_equal(
        legible(goal, end, hand.orientation, None),
        straight_line_p(end, hand.orientation, grasp),
    )
    assert legible.counters() == {"motions": 1, "motion_failures": 0}
    again = legible_motion(CUE_READER, scene, goal, hand.position, None)
    assert np.array_equal(again.positions, motion.positions)  # deterministic


def test_assistance_with_the_legible_p_gets_the_user_there(world):
    params = sample_user("direct", np.random.default_rng(3))
    legible = LegibleP(world.scene, CUE_READER)
    result = episode(world, params, 0, "aggressive", seed=3, p_policy=legible)
    assert result.success, result
    assert legible.counters()["motions"] >= 1


def test_a_user_with_no_observer_model_gets_the_optimised_p(world):
    assert policy_in_use("legible", None) == "optimised"
    assert policy_in_use("legible", CUE_READER) == "legible"
    assert isinstance(p_policy("legible", world.scene), OptimisedP)
    assert isinstance(p_policy("legible", world.scene, observer=CUE_READER), LegibleP)
