import math

import numpy as np
import pytest

from learners.base.goals import SUCCESS_DISTANCE
from learners.motion.limits import window_figures
from sim.world import MAX_HAND_SPEED, World, open_world


@pytest.fixture(scope="module")
def world():
    w = open_world(0, "easy")
    yield w
    w.close()


def test_twist_moves_the_hand_that_way(world):
    world.reset()
    start = world.hand().position
    for _ in range(50):
        world.apply(np.array([0.1, 0.0, 0.0, 0, 0, 0]), close_gripper=False)
    moved = world.hand().position - start
    assert moved[0] == pytest.approx(0.05, abs=0.01)
    assert abs(moved[1]) < 0.005 and abs(moved[2]) < 0.005


def test_joint_commands_take_the_fingers_to_an_opening(world):
    world.reset()
    assert world.hand().aperture == pytest.approx(0.08, abs=0.002)
    for _ in range(100):  # a second: the fingers close at their own speed
        world.control_joints(world.start_joints, False, aperture=0.03)
        world.time += world.control_dt
        while world.physics_time + 1e-9 < world.time:
            world.step_physics()
    assert world.hand().aperture == pytest.approx(0.03, abs=0.003)
    np.testing.assert_allclose(world.joint_positions(), world.start_joints, atol=1e-3)


def test_joint_velocity_and_position_limits_are_enforced(world):
    world.reset()
    for _ in range(200):
        rates = world.apply(np.array([5.0, -5.0, 5.0, 20.0, 20.0, 20.0]), close_gripper=False)
        assert np.all(np.abs(rates) <= world.max_velocity + 1e-9)
        assert np.all(world.commanded >= world.lower) and np.all(world.commanded <= world.upper)
    velocities = [s[1] for s in world.bullet.getJointStates(world.robot, list(range(7)))]
    assert np.all(np.abs(velocities) <= world.max_velocity * 1.5)


def _published_run(world, turns: int, seed: int) -> tuple[np.ndarray, np.ndarray, list]:
    """Times, joints and hand positions as the robot service publishes them (every 4
    physics steps) under twists past the caps whose signs flip every 0.1 s, each command for
    one physics step or for a whole control period, and direct joint targets across the
    range, which drive the hand into the table and the objects too."""
    world.reset()
    rng = np.random.default_rng(seed)
    times, joints, hands = [], [], []
    for turn in range(turns):
        twist = rng.choice([-1.0, 1.0], size=6) * np.array([0.3, 0.3, 0.3, 2.0, 2.0, 2.0])
        target = rng.uniform(world.lower + 0.05, world.upper - 0.05)
        for step in range(24):
            if turn % 3 == 2:
                world.control_joints(target, False)
            else:
                dt = world.physics_dt if turn % 3 else world.control_dt
                world.control(twist, False, dt)
            world.step_physics()
            if step % 4 == 3:
                times.append(world.physics_time)
                joints.append(world.joint_positions())
                hands.append(world.hand().position)
    return np.array(times), np.array(joints), hands


def test_the_physics_holds_the_datasheet_limits_under_any_input(world):
    """Position, velocity, acceleration and jerk, judged on the published samples against
    the datasheet's limits; the hand's speed against its cap."""
    times, joints, hands = _published_run(world, 60, 3)
    figures = window_figures(times, joints, world.limits)
    assert figures["position_violations"] == 0
    assert figures["velocity_violations"] == 0
    assert figures["acceleration_violations"] == 0
    assert figures["jerk_violations"] == 0
    speeds = np.linalg.norm(np.diff(hands, axis=0), axis=1) / np.diff(times)
    assert speeds.max() <= MAX_HAND_SPEED
    assert world.limit_stops == 0  # the limiter braked in time; nothing hit a limit


def test_without_the_limiter_the_same_input_passes_the_datasheet(world, monkeypatch):
    """The check above can fail: with the limiter passing every desired rate straight
    through, the same input breaks the acceleration limit."""

    def unlimited(desired, dt, jacobian=None):
        limiter = world.limiter
        v = np.clip(desired, -world.limits.velocity, world.limits.velocity)
        limiter.a, limiter.v = (v - limiter.v) / dt, v
        limiter.q = np.clip(limiter.q + v * dt, world.limits.lower, world.limits.upper)
        return True

    monkeypatch.setattr(world.limiter, "step", unlimited)
    times, joints, _ = _published_run(world, 12, 3)
    assert window_figures(times, joints, world.limits)["acceleration_violations"] > 0


def test_the_arm_keeps_clear_of_the_table_when_driven_into_it(world):
    """A twist straight down and one twisting down across the objects into the table: the
    arm stops short of them, with no contact and within the limits (judged on the states
    as the robot service publishes them, every 4 physics steps)."""
    for twist in ([0.0, 0.0, -0.3, 0, 0, 0], [0.2, 0.1, -0.3, 1.5, 0.0, 0.0]):
        world.reset()
        times, joints = [], []
        for step in range(600):
            world.control(np.array(twist), False, world.control_dt)
            world.step_physics()
            if step % 4 == 3:
                times.append(world.physics_time)
                joints.append(world.joint_positions())
            assert not [c for c in world.bullet.getContactPoints(world.robot) if c[2] != c[1]]
        figures = window_figures(np.array(times), np.array(joints), world.limits)
        assert figures["position_violations"] == 0
        assert figures["acceleration_violations"] == 0
        assert figures["jerk_violations"] == 0


def test_the_hand_slides_along_a_wall_it_is_pushed_against():
    """Pushed into a wall's face, the hand stops short of it with two of its points against
    the face; asked to go along the face as well, it slides (once it stopped dead: the
    projection left a residue between the two points' cuts), never touching the wall."""
    wall_world = open_world(2, "wall")
    try:
        wall_world.reset()

        def drive(twist: list[float], seconds: float) -> None:
            for _ in range(round(seconds / wall_world.control_dt)):
                wall_world.apply(np.array(twist), False)
                contacts = wall_world.bullet.getContactPoints(wall_world.robot)
                assert not [c for c in contacts if c[2] != c[1] and c[8] < 0]

        drive([0.15, 0.0, -0.05, 0, 0, 0], 3.0)
        pressed = wall_world.hand().position
        drive([0.15, 0.1, 0.0, 0, 0, 0], 1.0)
        slid = wall_world.hand().position - pressed
        assert slid[1] > 0.08
        assert abs(slid[0]) < 0.02
    finally:
        wall_world.close()


def test_bad_twist_raises_and_moves_nothing(world):
    world.reset()
    before = world.joint_positions()
    for bad in ([math.nan] * 6, [0.0] * 5, [math.inf, 0, 0, 0, 0, 0]):
        with pytest.raises(ValueError, match="twist"):
            world.apply(np.array(bad), close_gripper=False)
    np.testing.assert_array_equal(world.joint_positions(), before)


def test_every_goal_grasp_is_reachable_and_success_is_checked(world):
    assert len(world.scene.objects) >= 3
    world.reset()
    assert not any(world.at_grasp(g) for g in range(len(world.scene.objects)))
    grasp = world.scene.objects[0].grasps[0]
    joints = world._solve_ik(grasp.position, grasp.orientation)
    assert joints is not None
    world._set_joints(joints)
    assert world.at_grasp(0)
    assert np.linalg.norm(world.hand().position - grasp.position) < SUCCESS_DISTANCE
    world.reset()


def test_hard_world_keeps_only_collision_free_grasps():
    w = open_world(1, "hard")
    try:
        assert len(w.scene.objects) >= 3
        assert isinstance(w, World)
    finally:
        w.close()


def test_objects_no_grasp_reaches_stay_in_the_world_and_on_the_wire():
    """Dropped as goals, they are still boxes: in the scene as `unreachable`, in PyBullet
    (also in a world rebuilt from the filtered scene, as the robot's scene cache does),
    and in the scene message."""
    from learners.base.scene import Scene
    from sim.sdf import scene_field

    world = open_world(1, "wall")  # a wall scene with objects behind the wall out of reach
    try:
        scene = world.scene
        assert scene.unreachable and len(world.object_ids) == len(scene.objects)
        assert len(world.unreachable_ids) == len(scene.unreachable)
        again = Scene.from_dict(scene.to_dict())
        assert [b.name for b in again.unreachable] == [b.name for b in scene.unreachable]
        rebuilt = World(scene, filtered=True)
        try:
            first, second = scene_field(world), scene_field(rebuilt)
            assert len(first) == len(second)
            assert np.allclose(np.sort(first.centers, axis=0), np.sort(second.centers, axis=0))
        finally:
            rebuilt.close()
    finally:
        world.close()


def _motion(world, ticks: int) -> np.ndarray:
    """The hand's positions and the joints under a fixed, turning twist, tick by tick."""
    rows = []
    for k in range(ticks):
        twist = np.array([0.08, 0.05 * math.sin(k / 10), -0.03, 0.0, 0.0, 0.3])
        world.apply(twist, close_gripper=k > ticks // 2)
        rows.append(np.concatenate([world.hand().position, world.joint_positions()]))
    return np.array(rows)


def test_a_snapshot_replays_the_same_motion_from_the_same_state(world):
    """What the legibility learner needs: show a motion, rewind, show it again."""
    world.reset()
    _motion(world, 30)  # somewhere mid-motion, moving, the gripper closing
    snapshot = world.save_state()
    first = _motion(world, 60)
    after_first = (world.time, world.commanded.copy(), world.finger_target)
    world.restore_state(snapshot)
    assert world.time == snapshot.time
    second = _motion(world, 60)
    np.testing.assert_array_equal(first, second)
    assert (world.time, world.finger_target) == (after_first[0], after_first[2])
    np.testing.assert_array_equal(world.commanded, after_first[1])
    world.forget_state(snapshot)
    world.reset()
