"""The trajectory optimiser (learners/motion/chomp.py) on the Panda in PyBullet scenes."""

import json
import subprocess
import sys

import numpy as np
import pytest

from learners.assist.optimised import grasp_set
from learners.motion.chomp import Chomp, ChompSettings, PlanningError
from learners.motion.sdf import BoxField
from sim.panda import panda_model
from sim.planning import planner
from sim.world import open_world


@pytest.fixture(scope="module")
def wall_world():
    world = open_world(3, "wall")
    yield world
    world.close()


def test_the_gradient_is_the_derivative_of_the_objective(wall_world, rng):
    chomp = planner(wall_world, 0, ChompSettings(waypoints=8))
    start = wall_world.start_joints
    xi, _ = chomp.initial(start, grasp_set(wall_world.scene, 0))
    xi = xi + rng.normal(0, 0.05, xi.shape)
    _, grad = chomp.objective(start, xi)
    step = 1e-6
    for t in (0, 3, 7):
        for j in range(7):
            dx = np.zeros_like(xi)
            dx[t, j] = step
            ahead, _ = chomp.objective(start, xi + dx)
            behind, _ = chomp.objective(start, xi - dx)
            assert grad[t, j] == pytest.approx((ahead - behind) / (2 * step), rel=1e-4, abs=1e-6)


def test_smoothness_is_zero_standing_still_and_grows_with_speed(wall_world):
    chomp = planner(wall_world, 0)
    start = wall_world.start_joints
    still = np.tile(start, (chomp.settings.waypoints, 1))
    assert chomp._smoothness(start, still)[0] == 0.0
    line = start + np.linspace(0, 1, chomp.settings.waypoints + 1)[1:, None] * 0.5
    twice = start + np.linspace(0, 1, chomp.settings.waypoints + 1)[1:, None] * 1.0
    value = chomp._smoothness(start, line)[0]
    assert value > 0 and chomp._smoothness(start, twice)[0] == pytest.approx(4 * value)
    # a straight line is the smoothest way between its ends: bending it costs
    bent = line.copy()
    bent[len(bent) // 2] += 0.1
    assert chomp._smoothness(start, bent)[0] > value


@pytest.mark.parametrize("seed", [1, 3, 5, 8])
def test_plans_are_clear_and_end_on_a_grasp_of_the_goal(seed):
    world = open_world(seed, "wall")
    try:
        goal = seed % len(world.scene.objects)
        chomp = planner(world, goal)
        goals = grasp_set(world.scene, goal)
        plan = chomp.plan(world.start_joints, goals)
        assert plan.ok(chomp.settings), plan
        assert plan.trajectory.shape == (chomp.settings.waypoints + 1, 7)
        np.testing.assert_array_equal(plan.trajectory[0], world.start_joints)
        chain = panda_model().chain
        assert np.all(plan.trajectory >= chain.lower) and np.all(plan.trajectory <= chain.upper)
        # the hand really is at a grasp of the goal: check it in PyBullet
        world._set_joints(plan.trajectory[-1])
        assert world.at_grasp(goal)
    finally:
        world.close()


def test_a_warm_replan_from_a_moved_start_is_clear(wall_world):
    chomp = planner(wall_world, 1)
    goals = grasp_set(wall_world.scene, 1)
    plan = chomp.plan(wall_world.start_joints, goals)
    again = chomp.replan(plan.trajectory[5], goals, plan)
    assert again.ok(chomp.settings)
    np.testing.assert_array_equal(again.trajectory[0], plan.trajectory[5])


def test_the_same_task_gives_the_same_trajectory_bit_for_bit(wall_world):
    first = planner(wall_world, 2).plan(wall_world.start_joints, grasp_set(wall_world.scene, 2))
    second = planner(wall_world, 2).plan(wall_world.start_joints, grasp_set(wall_world.scene, 2))
    assert first.trajectory.tobytes() == second.trajectory.tobytes()


PLAN_ELSEWHERE = """
import json, sys
from learners.assist.optimised import grasp_set
from sim.planning import planner
from sim.world import open_world
world = open_world(3, "wall")
plan = planner(world, 2).plan(world.start_joints, grasp_set(world.scene, 2))
print(json.dumps(plan.trajectory.tobytes().hex()))
"""


@pytest.mark.slow
def test_another_process_plans_the_same_trajectory(wall_world):
    here = planner(wall_world, 2).plan(wall_world.start_joints, grasp_set(wall_world.scene, 2))
    result = subprocess.run(
        [sys.executable, "-c", PLAN_ELSEWHERE], capture_output=True, text=True, timeout=120
    )
    assert result.returncode == 0, result.stderr
    assert bytes.fromhex(json.loads(result.stdout.splitlines()[-1])) == here.trajectory.tobytes()


def test_bad_tasks_are_refused_with_a_clear_error(wall_world):
    chomp = planner(wall_world, 0)
    goals = grasp_set(wall_world.scene, 0)
    start = wall_world.start_joints.copy()
    with pytest.raises(PlanningError, match="finite"):
        chomp.plan(np.where(np.arange(7) == 2, np.nan, start), goals)
    with pytest.raises(PlanningError, match="joint limits"):
        chomp.plan(start + np.array([0, 0, 0, 5.0, 0, 0, 0]), goals)
    inside = BoxField(
        np.array([[0.3, 0.0, 0.3]]), np.eye(3)[None], np.array([[0.4, 0.4, 0.4]])
    )  # a box around the whole arm
    with pytest.raises(PlanningError, match="in collision"):
        Chomp(panda_model(), inside).plan(start, goals)
    far = grasp_set(wall_world.scene, 0)
    unreachable = type(far)(far.positions + np.array([2.0, 0.0, 0.0]), far.quats)
    with pytest.raises(PlanningError, match="reachable"):
        chomp.plan(start, unreachable)


@pytest.mark.slow
def test_assistance_with_the_optimised_p_gets_the_user_there():
    from learners.assist.optimised import OptimisedP
    from sim.users import sample_user
    from tests.helpers import episode

    world = open_world(1, "wall")
    try:
        rng = np.random.default_rng(3)
        optimised = OptimisedP(world.scene, panda_model())
        result = episode(
            world, sample_user("direct", rng), 0, "aggressive", seed=3, p_policy=optimised
        )
        assert result.success, result
        assert optimised.calls > 0 and optimised.counters()["plans"] >= 1
    finally:
        world.close()


def test_background_planning_answers_at_once_then_follows_the_same_plan(wall_world):
    """On the real clock P must not wait ~120 ms for a cold plan: it is the straight line
    until the planner thread has one, then the twist the inline planner gives."""
    import threading
    import time
    from concurrent.futures import ThreadPoolExecutor

    from learners.assist.optimised import OptimisedP
    from learners.assist.policy import closest_grasp, straight_line_p
    from services.planner import BackgroundPlans
    from sim.policies import plan_for_panda

    scene, hand, joints = wall_world.scene, wall_world.hand(), wall_world.start_joints
    inline = OptimisedP(scene, panda_model())
    pool = ThreadPoolExecutor(1)
    background = OptimisedP(
        scene, panda_model(), plans=BackgroundPlans(scene, pool, plan_for_panda)
    )
    try:
        grasp = closest_grasp(scene.goal_set(), 0, hand.position, hand.orientation)
        straight = straight_line_p(hand.position, hand.orientation, grasp)
        first = background(0, hand.position, hand.orientation, joints)
        assert np.array_equal(first, straight)
        deadline = time.monotonic() + 20
        while background.plans.latest(0) is None and time.monotonic() < deadline:
            time.sleep(0.01)
        followed = background(0, hand.position, hand.orientation, joints)
        planned = inline(0, hand.position, hand.orientation, joints)
        assert not np.allclose(planned, straight)
        assert np.array_equal(followed, planned)
    finally:
        background.close()
        pool.shutdown()
    assert all(thread.name != "planner" for thread in threading.enumerate())
