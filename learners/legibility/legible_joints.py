"""Legible motion optimised on the arm's joints: the second stage after
learners/legibility/legible.py.

The hand-space motion is first played by the arm (learners/legibility/playback.py `track`: damped
least squares, sample by sample); where the arm cannot follow it (a hand turned outward at
the wrist's limit), what it shows is less legible than what was made. Here the joint
trajectory itself is optimised for the same objective, eq. 9's legibility of the hand
motion the joints give (forward kinematics in torch, learners/motion/torch_kinematics.py, so
autograd carries the gradient through the arm), subject to

    trust region  C[FK(q)] <= (1 + eps) C*, C and C* as in learners/legibility/legible.py;
    ends          the first and last samples held (the start, and the grasp the tracker
                  reached);
    limits        every joint within its limits (a projection after every step);
    clearance     the arm's collision spheres and the grasp point keep CLEARANCE from the
                  scene but the goal (a penalty).

Covariant gradient ascent in joint space (the smoothness metric over time, per joint) with a
backtracking step: a step is taken only if it improves the objective and keeps the motion in
the trust region, so the result is never less legible, under the model, than the tracked
motion it starts from, and is deterministic for the same task and model.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from learners.legibility.legible import (
    CLEARANCE,
    EPSILON,
    PENALTY,
    TOLERANCE,
    _box_distance,
    _cost,
    _model_features,
    _p_goal,
    _smoothness_inverse,
    expected_legibility,
    tilt_of,
)
from learners.legibility.observer import Layout, Snippet, Theta
from learners.legibility.playback import JointMotion
from learners.motion.chomp import RobotModel
from learners.motion.sdf import BoxField
from learners.motion.torch_kinematics import TorchChain

ITERATIONS = 100


@dataclass(frozen=True)
class JointLegible:
    """A legible motion on the joints: what the arm plays, and how it scores."""

    joints: np.ndarray  # (K, dof)
    snippet: Snippet  # the hand motion they give (and the opening)
    clearance: float  # m: the arm's spheres' and the grasp point's, the nearest (the goal
    # left out of the field)
    cost_ratio: float  # C / C* of that hand motion
    legibility: float  # under the model it was made for
    started_from: float  # the tracked motion's legibility, before this stage


def on_joints(
    model: RobotModel,
    layout: Layout,
    goal: int,
    theta: Theta,
    field: BoxField,
    tracked: JointMotion,
    epsilon: float = EPSILON,
    iterations: int = ITERATIONS,
) -> JointLegible:
    """Optimise the tracked joints of a legible motion for `theta` (module docstring)."""
    chain = TorchChain(model.chain)
    tool = model.tool_link
    times = torch.as_tensor(tracked.snippet.times)
    aperture = torch.as_tensor(tracked.snippet.aperture)
    lower = torch.as_tensor(model.chain.lower)
    upper = torch.as_tensor(model.chain.upper)
    links = torch.as_tensor(model.sphere_links)
    centers = torch.as_tensor(model.sphere_centers)
    radii = torch.as_tensor(model.sphere_radii)
    q_all = torch.as_tensor(tracked.joints)
    first, last = q_all[:1], q_all[-1:]
    best_cost = float(np.sum((layout.goals[goal] - layout.start) ** 2))  # C*
    bound = (1.0 + epsilon) * best_cost
    inverse = _smoothness_inverse(len(q_all) - 2, free_end=False)

    def motion(inner):
        q = torch.cat([first, inner, last])
        frames = chain.frames(q)
        hand = frames[:, tool]
        return q, frames, hand[:, :3, 3], hand[:, :3, 2]

    def clearance(frames, x):
        """The nearest the arm's spheres come to the scene at each sample past the first,
        and the grasp point at each inner sample (the last is at the goal's grasp)."""
        spheres = (frames[1:, links, :3, :3] @ centers[None, :, :, None]).squeeze(-1)
        spheres = spheres + frames[1:, links, :3, 3]
        arm = _box_distance(field, spheres.reshape(-1, 3)).reshape(len(spheres), -1) - radii
        return arm.min(dim=1).values, _box_distance(field, x[1:-1])

    def scores(inner):
        """(the objective to lower, the trust region's cost C, legibility)."""
        _, frames, x, approach = motion(inner)
        features = _model_features(layout, theta, times, x, approach, aperture)
        legible = expected_legibility(_p_goal(features, theta, goal), times)
        arm, grasp_point = clearance(frames, x)
        near = torch.relu(CLEARANCE - arm[:-1]).square().sum()  # the last sample is held
        near = near + torch.relu(CLEARANCE - grasp_point).square().sum()
        return -legible + PENALTY * near, _cost(x, tilt_of(approach), aperture), legible

    inner = q_all[1:-1].clone()
    current, cost, start_legibility = (float(v) for v in scores(inner))
    step, was_restoring = None, False
    for _ in range(iterations):
        # Outside the trust region (the arm could not follow the hand-space motion), first
        # back into it: descend C; inside, ascend legibility and stay in.
        restoring = cost > bound
        variable = inner.clone().requires_grad_(True)
        objective, trust, _ = scores(variable)
        (trust / best_cost if restoring else objective).backward()
        direction = inverse @ variable.grad
        if float(torch.sum(direction**2)) <= 1e-18:
            break
        if step is None or restoring != was_restoring:
            step = 0.05 / float(direction.abs().max())  # turns a joint ~0.05 rad at most
        was_restoring = restoring
        for _ in range(12):
            candidate = torch.minimum(torch.maximum(inner - step * direction, lower), upper)
            value, candidate_cost, _ = (float(v) for v in scores(candidate))
            if restoring:
                better = candidate_cost < cost
            else:
                better = value < current and candidate_cost <= bound
            if better:
                gained = (cost - candidate_cost) / best_cost if restoring else current - value
                inner, current, cost = candidate, value, candidate_cost
                step *= 1.5
                break
            step *= 0.5
        else:
            break  # no step improves it: a local optimum
        if gained < TOLERANCE and not restoring:
            break
    with torch.no_grad():
        q, frames, x, approach = motion(inner)
        features = _model_features(layout, theta, times, x, approach, aperture)
        value = float(expected_legibility(_p_goal(features, theta, goal), times))
        shown = Snippet(tracked.snippet.times, x.numpy(), approach.numpy(), aperture.numpy())
        nearest = min(float(c.min()) for c in clearance(frames, x))
    return JointLegible(
        q.numpy(),
        shown,
        nearest,
        cost / best_cost,
        value,
        start_legibility,
    )
