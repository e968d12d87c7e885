import numpy as np
import pytest
import torch

from learners.legibility import legible
from learners.legibility.legible import EPSILON, POSITION_ONLY, generate, predictable
from learners.legibility.observer import (
    OPEN,
    Theta,
    answer_probabilities,
    cue_features,
    layout_of,
    legibility,
)
from learners.legibility.queries import snippet_for
from learners.motion.sdf import geometry_field
from sim.scenes import make_scene

SCENE = make_scene(3, "legibility")
LAYOUT = layout_of(SCENE)
CUE_READER = Theta(np.array([0.2, 0.4, 0.4]), np.array(15.0), np.array(0.5))


@pytest.fixture(scope="module")
def motions():
    goal = 1  # the middle one: the path alone cannot make it legible
    field = geometry_field(SCENE, leave_out=goal)
    return goal, field, generate(LAYOUT, goal, CUE_READER, field)


def test_torch_features_and_probabilities_match_numpy():
    base = predictable(LAYOUT, 0)
    snippet = snippet_for(
        LAYOUT, base.times, base.positions + 0.01 * np.sin(base.times)[:, None], 2, 1
    )
    numpy_features = cue_features(LAYOUT, snippet)
    torch_features = legible._features(
        LAYOUT,
        torch.as_tensor(snippet.positions),
        torch.as_tensor(snippet.approach),
        torch.as_tensor(snippet.aperture),
    )
    np.testing.assert_allclose(torch_features.numpy(), numpy_features, atol=1e-12)
    p = legible._p_goal(torch_features, CUE_READER, 2).numpy()
    np.testing.assert_allclose(p, answer_probabilities(numpy_features, CUE_READER)[0][:, 2])


def test_the_gradient_matches_finite_differences():
    base = predictable(LAYOUT, 0)
    x = torch.as_tensor(base.positions).clone().requires_grad_(True)
    approach = torch.as_tensor(snippet_for(LAYOUT, base.times, base.positions, 0, None).approach)
    aperture = torch.full((len(base.times),), 0.06, dtype=torch.float64)
    times = torch.as_tensor(base.times)

    def value(points):
        features = legible._features(LAYOUT, points, approach, aperture)
        return legible._legibility(legible._p_goal(features, CUE_READER, 0), times)

    value(x).backward()
    h = 1e-6
    for k, i in ((5, 0), (10, 1), (20, 2)):
        up, down = x.detach().clone(), x.detach().clone()
        up[k, i] += h
        down[k, i] -= h
        numeric = (float(value(up)) - float(value(down))) / (2 * h)
        assert float(x.grad[k, i]) == pytest.approx(numeric, rel=1e-4, abs=1e-8)


def test_legible_motion_keeps_the_trust_region_the_ends_and_the_clearance(motions):
    goal, _, motion = motions
    s = motion.snippet
    assert motion.cost_ratio <= 1.0 + EPSILON + 1e-9
    np.testing.assert_allclose(s.positions[[0, -1]], [LAYOUT.start, LAYOUT.goals[goal]])
    np.testing.assert_allclose(s.approach[[0, -1]], [[0, 0, -1], [0, 0, -1]], atol=1e-12)
    assert s.aperture[0] == OPEN and s.aperture[-1] >= LAYOUT.preshapes[goal] - 1e-12
    assert np.all(s.aperture <= OPEN + 1e-12)
    assert motion.clearance >= 0.005
    tilt = np.degrees(np.arccos(np.clip(-s.approach[:, 2], -1, 1)))
    assert tilt.max() <= np.degrees(legible.MAX_TILT) + 1e-6


def test_legible_motion_is_more_legible_and_deterministic(motions):
    goal, field, motion = motions
    base = predictable(LAYOUT, goal)
    p_base = answer_probabilities(cue_features(LAYOUT, base), CUE_READER)[0][:, goal]
    assert motion.legibility > legibility(base.times, p_base) + 0.1
    again = generate(LAYOUT, goal, CUE_READER, field)
    np.testing.assert_array_equal(again.snippet.positions, motion.snippet.positions)
    np.testing.assert_array_equal(again.snippet.aperture, motion.snippet.aperture)
    path_only = generate(LAYOUT, goal, POSITION_ONLY, field, cues=False)
    np.testing.assert_allclose(path_only.snippet.aperture, OPEN)
    assert path_only.cost_ratio <= 1.0 + EPSILON + 1e-9


def test_torch_kinematics_match_the_numpy_chain_and_its_jacobian():
    from learners.motion.torch_kinematics import TorchChain
    from sim.panda import panda_model

    model = panda_model()
    chain = TorchChain(model.chain)
    rng = np.random.default_rng(0)
    q = rng.uniform(model.chain.lower, model.chain.upper, size=(5, model.chain.dof))
    frames, _, _ = model.chain.frames(q)
    np.testing.assert_allclose(chain.frames(torch.as_tensor(q)).numpy(), frames, atol=1e-12)
    tool = model.tool_link
    _, jac = model.chain.points(q[:1], np.array([tool]), np.zeros((1, 3)))
    torch_jac = torch.autograd.functional.jacobian(
        lambda joints: chain.link_pose(joints[None], tool)[0][0], torch.as_tensor(q[0])
    )
    np.testing.assert_allclose(torch_jac.numpy(), jac[0, 0], atol=1e-10)


def test_the_arm_plays_a_legible_motion_closely_and_clear_of_the_scene(motions):
    from learners.base.geometry import quat_to_matrix
    from learners.legibility.playback import hand_rotations, track
    from sim.panda import panda_model
    from sim.world import open_world

    goal, field, motion = motions
    world = open_world(SCENE.seed, "legibility", 3)
    start_joints = world.start_joints.copy()
    world.close()
    start = quat_to_matrix(SCENE.start_orientation)
    end = quat_to_matrix(SCENE.objects[goal].grasps[0].orientation)
    rotations = hand_rotations(motion.snippet, start, end)
    np.testing.assert_allclose(rotations[0], start, atol=1e-12)
    np.testing.assert_allclose(rotations[-1], end, atol=1e-9)
    played = track(panda_model(), start_joints, motion.snippet, rotations, field)
    assert played.tracking_error < 0.005
    assert played.clearance >= 0.005
    np.testing.assert_allclose(played.snippet.approach, motion.snippet.approach, atol=0.02)


def test_legibility_on_the_joints_keeps_the_trust_region_the_ends_and_the_limits(motions):
    """The joint stage: from a motion the arm plays as made, never less legible and still
    in the trust region; from one pushed out of it (the arm's joints perturbed mid-motion),
    back inside; the ends held, every joint in its limits, the arm clear, deterministic."""
    from learners.base.geometry import quat_to_matrix
    from learners.legibility.legible_joints import on_joints
    from learners.legibility.playback import JointMotion, hand_rotations, track
    from sim.panda import panda_model
    from sim.world import open_world

    goal, field, motion = motions
    world = open_world(SCENE.seed, "legibility", 3)
    start_joints = world.start_joints.copy()
    world.close()
    robot = panda_model()
    start = quat_to_matrix(SCENE.start_orientation)
    end = quat_to_matrix(SCENE.objects[goal].grasps[0].orientation)
    tracked = track(
        robot, start_joints, motion.snippet, hand_rotations(motion.snippet, start, end), field
    )
    result = on_joints(robot, LAYOUT, goal, CUE_READER, field, tracked)
    assert result.legibility >= result.started_from - 1e-12
    assert result.cost_ratio <= 1.0 + EPSILON + 1e-9
    again = on_joints(robot, LAYOUT, goal, CUE_READER, field, tracked)
    np.testing.assert_array_equal(again.joints, result.joints)

    bump = np.sin(np.linspace(0.0, np.pi, len(tracked.joints)))[:, None] * np.array(
        [0.0, 0.25, 0.0, -0.25, 0.0, 0.3, 0.0]
    )
    joints = np.clip(tracked.joints + bump, robot.chain.lower, robot.chain.upper)
    frames, _, _ = robot.chain.frames(joints)
    hand = frames[:, robot.tool_link]
    pushed = JointMotion(
        joints,
        type(tracked.snippet)(
            tracked.snippet.times, hand[:, :3, 3], hand[:, :3, 2], tracked.snippet.aperture
        ),
        0.0,
        0.0,
    )
    shown = pushed.snippet
    tilt = shown.approach[:, :2] / -shown.approach[:, 2:]
    cost = legible._cost(*(torch.as_tensor(v) for v in (shown.positions, tilt, shown.aperture)))
    c_star = float(np.sum((LAYOUT.goals[goal] - LAYOUT.start) ** 2))
    assert float(cost) / c_star > 1.0 + EPSILON  # pushed out of the trust region
    restored = on_joints(robot, LAYOUT, goal, CUE_READER, field, pushed)
    assert restored.cost_ratio <= 1.0 + EPSILON + 1e-9
    np.testing.assert_array_equal(restored.joints[[0, -1]], joints[[0, -1]])
    assert np.all(restored.joints >= robot.chain.lower) and np.all(
        restored.joints <= robot.chain.upper
    )
    assert restored.clearance >= 0.005
    frames, _, _ = robot.chain.frames(restored.joints)
    np.testing.assert_allclose(
        frames[:, robot.tool_link, :3, 3], restored.snippet.positions, atol=1e-12
    )


def test_a_posterior_batch_scores_each_particle_and_legibility_averages_over_them():
    base = predictable(LAYOUT, 0)
    snippet = snippet_for(LAYOUT, base.times, base.positions, 0, 0)
    features = legible._features(
        LAYOUT,
        torch.as_tensor(snippet.positions),
        torch.as_tensor(snippet.approach),
        torch.as_tensor(snippet.aperture),
    )
    other = Theta(np.array([0.8, 0.1, 0.1]), np.array(5.0), np.array(0.3))
    batch = Theta(
        np.stack([CUE_READER.weights, other.weights]),
        np.array([CUE_READER.beta, other.beta]),
        np.array([CUE_READER.threshold, other.threshold]),
    )
    p = legible._p_goal(features, batch, 0)
    assert p.shape == (2, len(base.times))
    for row, theta in enumerate((CUE_READER, other)):
        np.testing.assert_allclose(p[row].numpy(), legible._p_goal(features, theta, 0).numpy())
    times = torch.as_tensor(base.times)
    each = [
        float(legible._legibility(legible._p_goal(features, t, 0), times))
        for t in (CUE_READER, other)
    ]
    assert float(legible.expected_legibility(p, times)) == pytest.approx(np.mean(each))


def test_motion_for_a_posterior_of_one_observers_copies_is_that_observers(motions):
    goal, field, made = motions
    copies = Theta(
        np.tile(CUE_READER.weights, (4, 1)),
        np.full(4, CUE_READER.beta),
        np.full(4, CUE_READER.threshold),
    )
    for_batch = generate(LAYOUT, goal, copies, field)
    np.testing.assert_allclose(for_batch.snippet.positions, made.snippet.positions, atol=1e-9)
    assert for_batch.legibility == pytest.approx(made.legibility)
