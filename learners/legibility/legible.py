"""Legible motion for one observer model (Dragan & Srinivasa, RSS 2013), in the hand's space.

A motion is n + 1 samples, uniform in time, of the grasp point x_k, the approach axis's
horizontal tilt t_k (the axis is normalise(down + t_k): top grasps want it straight down at
the end) and the gripper's opening w_k. It maximises eq. 9's legibility under an observer
model theta (learners/legibility/observer.py, rewritten here in torch so autograd gives
the gradient) subject to

    trust region  C[xi] <= (1 + eps) C*[xi], C the predictability cost: the sum of squared
                  steps of the path, plus TILT_COST and APERTURE_COST times the tilt's and
                  the opening's; C* the predictable motion's (a straight line, the cues
                  neutral). Outside it the observer model is not to be trusted (RSS 2013).
    ends          x_0 the start and x_n the goal's grasp point; t_0 = t_n = 0; w_0 open and
                  w_n no narrower than the goal's preshape (the object must fit);
    limits        tilt at most MAX_TILT, opening within [0, OPEN];
    clearance     the grasp point keeps CLEARANCE from every box but the goal (a penalty,
                  checked after on the box field, learners/motion/sdf.py).

Covariant gradient ascent (`_optimise`) from deterministic starts, so the same task and
model give the same motion; after every step the deviation from the predictable motion is
scaled back onto the trust region exactly (C is quadratic in that scale, with no linear
term, because the predictable motion minimises C under the same ends).

learners/legibility/playback.py then plays a motion on the arm's model.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch

from learners.legibility import cue_bank as bank
from learners.legibility.observer import (
    APERTURE_SCALE,
    DOWN,
    FACING_SCALE,
    LAPSE,
    OPEN,
    PATH_SCALE,
    SHARPNESS,
    Layout,
    Snippet,
    Theta,
)
from learners.legibility.queries import snippet_for
from learners.motion.sdf import BoxField

EPSILON = 0.25  # the trust region's default size
MAX_TILT = math.radians(40.0)
TILT_COST = 0.01  # m^2 per rad^2: turning the hand a radian moves its fingertips ~10 cm
APERTURE_COST = 1.0  # per m^2 of opening
CLEARANCE = 0.02  # m
SAMPLES = 41
ITERATIONS = 100
TOLERANCE = 2e-5  # of legibility: a step that gains less ends the ascent
PENALTY = 1000.0  # per m^2 of a sample inside the clearance
SPEED = 0.15  # m/s: the duration of a motion is its predictable path's length at this speed


@dataclass(frozen=True)
class Motion:
    snippet: Snippet
    cost_ratio: float  # C / C*
    clearance: float  # m: the nearest the grasp point comes to a box but the goal's
    legibility: float  # under the model it was made for


def _features(layout: Layout, x, approach, aperture):
    """learners/legibility/observer.py's cue_features in torch: (K, G, 3)."""
    goals = torch.as_tensor(layout.goals)
    start = torch.as_tensor(layout.start)
    to_goal = goals[None] - x[:, None]
    distance = torch.linalg.norm(to_goal, dim=2)
    steps = torch.linalg.norm(x[1:] - x[:-1], dim=1)
    length = torch.cat([steps.new_zeros(1), torch.cumsum(steps, 0)])
    start_distance = torch.linalg.norm(goals - start, dim=1)
    path = (start_distance[None] - distance - length[:, None]) / PATH_SCALE
    turned = approach - torch.as_tensor(DOWN)
    facing = torch.einsum("kgi,ki->kg", to_goal, turned) / distance.clamp_min(1e-9)
    preshapes = torch.as_tensor(layout.preshapes)
    closed = torch.clamp((OPEN - aperture) / APERTURE_SCALE, 0.0, 1.0)[:, None]
    misfit = torch.abs(aperture[:, None] - preshapes[None]) / APERTURE_SCALE
    return torch.stack([path, facing / FACING_SCALE, -closed * misfit], dim=2)


def _bank_features(layout: Layout, times, x, approach, aperture):
    """learners/legibility/cue_bank.py's bank_features in torch: (K, G, 8). The angles are
    read inside (-1, 1) of their cosine, so that their gradient stays finite."""
    goals = torch.as_tensor(layout.goals)
    to_goal = goals[None] - x[:, None]
    distance = torch.linalg.norm(to_goal, dim=2)
    earlier = torch.searchsorted(times, times - bank.VELOCITY_WINDOW, side="left")
    span = times - times[earlier]
    velocity = (x - x[earlier]) / span.clamp_min(1e-9)[:, None]
    velocity = torch.where((span > 0)[:, None], velocity, torch.zeros_like(velocity))
    speed = torch.linalg.norm(velocity, dim=1).clamp_min(1e-12)[:, None]
    moving = speed >= bank.MIN_SPEED
    closing = torch.einsum("kgi,ki->kg", to_goal, velocity) / distance.clamp_min(1e-12)
    inside = 1.0 - 1e-7
    angle = torch.arccos(torch.clamp(closing / speed, -inside, inside))
    heading = torch.where(moving, -angle / bank.HEADING_SCALE, torch.zeros_like(angle))
    tau = distance / closing.clamp_min(bank.MIN_SPEED)
    capped = torch.clamp(tau / bank.CONTACT_SCALE, max=bank.CONTACT_CAP)
    never = torch.full_like(capped, bank.CONTACT_CAP)  # a goal the hand does not close on
    capped = torch.where(closing >= bank.MIN_SPEED, capped, never)
    contact = torch.where(moving, -capped, torch.zeros_like(capped))
    axis = approach / torch.linalg.norm(approach, dim=1, keepdim=True)
    down = torch.as_tensor(DOWN)
    tilt = torch.arccos(torch.clamp(axis @ down, -inside, inside))
    along = torch.einsum("kgi,ki->kg", to_goal, axis).clamp_min(0.0)
    off = torch.linalg.norm(to_goal - along[..., None] * axis[:, None], dim=2)
    full = bank.POINT_FULL_TILT - bank.POINT_MIN_TILT
    read = torch.clamp((tilt - bank.POINT_MIN_TILT) / full, 0.0, 1.0)
    pointing = -read[:, None] * off / bank.POINT_SCALE
    slack = aperture[:, None] - torch.as_tensor(layout.widths)[None]
    misfit = torch.where(
        slack >= 0.0, slack / bank.FIT_SCALE, bank.FIT_WIDER - slack / bank.FIT_SCALE
    )
    closed = torch.clamp((OPEN - aperture) / bank.FIT_CLOSED, 0.0, 1.0)[:, None]
    nearness = -distance / bank.NEAR_SCALE
    extra = torch.stack([heading, contact, pointing, -closed * misfit, nearness], dim=2)
    return torch.cat([_features(layout, x, approach, aperture), extra], dim=2)


def _model_features(layout: Layout, theta: Theta, times, x, approach, aperture):
    """The features the model `theta` reads: the three cues, or the bank (by its weights)."""
    if np.asarray(theta.weights).shape[-1] == len(bank.BANK):
        return _bank_features(layout, times, x, approach, aperture)
    return _features(layout, x, approach, aperture)


def _p_goal(features, theta: Theta, goal: int):
    """P(the observer answers `goal`) at every sample: (K,) for one theta, (M, K) for a
    batch of M (a posterior's particles)."""
    weights = torch.as_tensor(np.asarray(theta.weights, dtype=float))
    beta = torch.as_tensor(np.asarray(theta.beta, dtype=float))
    threshold = torch.as_tensor(np.asarray(theta.threshold, dtype=float))
    if weights.ndim == 2:  # (M, C): (M, K, G) logits
        logits = beta[:, None, None] * torch.einsum("kgc,mc->mkg", features, weights)
        threshold = threshold[:, None]
    else:
        logits = beta * features @ weights
    belief = torch.softmax(logits, dim=-1)[..., goal]
    unsure = torch.sigmoid(SHARPNESS * (threshold - belief))
    return (1.0 - LAPSE) * belief * (1.0 - unsure) + LAPSE / (logits.shape[-1] + 1)


def _legibility(p_true, times):
    """Eq. 9 over the last axis: one legibility, or one per particle."""
    weight = times[-1] - times
    return torch.trapezoid(p_true * weight, times, dim=-1) / torch.trapezoid(weight, times)


def expected_legibility(p_true, times):
    """Legibility under the model: for a batch (particles drawn from a posterior, equally
    weighted), its mean over them, the posterior's expectation."""
    value = _legibility(p_true, times)
    return value if value.ndim == 0 else value.mean()


def _approach(tilt):
    down = torch.as_tensor(DOWN).expand(tilt.shape[0], 3)
    axis = down + torch.cat([tilt, tilt.new_zeros(tilt.shape[0], 1)], dim=1)
    return axis / torch.linalg.norm(axis, dim=1, keepdim=True)


def _cost(x, tilt, aperture):
    n = x.shape[0] - 1
    path = n * torch.sum((x[1:] - x[:-1]) ** 2)
    turn = n * torch.sum((tilt[1:] - tilt[:-1]) ** 2) * TILT_COST
    opening = n * torch.sum((aperture[1:] - aperture[:-1]) ** 2) * APERTURE_COST
    return path + turn + opening


def tilt_of(approach: torch.Tensor) -> torch.Tensor:
    """The approach axes' horizontal tilt t (the axis ~ down + t)."""
    return approach[:, :2] / (-approach[:, 2:]).clamp_min(1e-6)


def _box_distance(field: BoxField, points):
    """The signed distance from points (K, 3) to the nearest box, in torch."""
    centers = torch.as_tensor(field.centers)
    rotations = torch.as_tensor(field.rotations)
    half = torch.as_tensor(field.half_extents)
    local = torch.einsum("bji,kbj->kbi", rotations, points[:, None] - centers[None])
    q = torch.abs(local) - half[None]
    outside = torch.linalg.norm(q.clamp_min(0.0), dim=2)
    inside = q.max(dim=2).values.clamp_max(0.0)
    return (outside + inside).min(dim=1).values


def predictable(layout: Layout, goal: int, samples: int = SAMPLES) -> Snippet:
    """The straight line to the goal's grasp point with neutral cues, at SPEED."""
    s = np.linspace(0.0, 1.0, samples)[:, None]
    positions = layout.start + s * (layout.goals[goal] - layout.start)
    duration = float(np.linalg.norm(layout.goals[goal] - layout.start)) / SPEED
    return Snippet(
        np.linspace(0.0, duration, samples),
        positions,
        np.tile(DOWN, (samples, 1)),
        np.full(samples, OPEN),
    )


def generate(
    layout: Layout,
    goal: int,
    theta: Theta,
    field: BoxField,
    epsilon: float = EPSILON,
    cues: bool = True,
    iterations: int = ITERATIONS,
) -> Motion:
    """The most legible motion to `goal` for an observer theta within the trust region;
    `cues=False` keeps the hand's orientation and opening neutral (path only).

    The objective is not concave: from an open, unturned hand, closing a little reads as a
    wider object and turning a little as a nearer one, so the gradient keeps the cues
    neutral where showing them in full would pay. With cues, the optimiser therefore starts
    twice, deterministically: from the predictable motion and from it with the cues shown
    toward the goal (turned and preshaped early, scaled into the trust region), and keeps
    the more legible motion that keeps its clearance."""
    starts = (False, True) if cues else (False,)
    motions = [
        _optimise(layout, goal, theta, field, epsilon, cues, iterations, first) for first in starts
    ]
    clear = [m for m in motions if m.clearance >= CLEARANCE - 1e-3] or motions
    return max(clear, key=lambda m: m.legibility)


def _smoothness_inverse(count: int, free_end: bool) -> torch.Tensor:
    """The inverse of the smoothness metric n K^T K over `count` samples whose first
    neighbour is held (and whose last is too, unless `free_end`)."""
    n = count + (0 if free_end else 1)
    metric = 2.0 * np.eye(count) - np.eye(count, k=1) - np.eye(count, k=-1)
    if free_end:
        metric[-1, -1] = 1.0
    return torch.as_tensor(np.linalg.inv(n * metric))


def _optimise(
    layout: Layout,
    goal: int,
    theta: Theta,
    field: BoxField,
    epsilon: float,
    cues: bool,
    iterations: int,
    cues_first: bool,
) -> Motion:
    """Covariant gradient ascent on legibility (the trust region's own metric, so a push on
    one sample moves its neighbours smoothly, as CHOMP's update does), projected onto the
    limits and the trust region after every step, with a backtracking step size: every
    accepted step improves the objective."""
    base = predictable(layout, goal)
    times = torch.as_tensor(base.times)
    x0 = torch.as_tensor(base.positions)
    n = len(base.times) - 1
    # the deviation from the predictable motion: the path's inner samples, the tilt's, and
    # the opening's (all but the first, which is open)
    dx = torch.zeros(n - 1, 3, dtype=torch.float64)
    tilt = torch.zeros(n - 1, 2, dtype=torch.float64)
    dw = torch.zeros(n, dtype=torch.float64)
    if cues_first:  # the second start: cues shown toward the goal, as the pool's
        shown = snippet_for(layout, base.times, base.positions, goal, goal)
        tilt = torch.as_tensor(-shown.approach[1:-1, :2] / shown.approach[1:-1, 2:])
        dw = torch.as_tensor(shown.aperture[1:] - OPEN)
    end_dw = float(layout.preshapes[goal]) - OPEN  # the opening may not end narrower
    max_tan = math.tan(MAX_TILT)
    best_cost = float(np.linalg.norm(base.positions[-1] - base.positions[0]) ** 2)  # C*
    budget = epsilon * best_cost
    inner_inverse = _smoothness_inverse(n - 1, free_end=False)
    free_inverse = _smoothness_inverse(n, free_end=True)

    def full(dx, tilt, dw):
        return (
            torch.cat([dx.new_zeros(1, 3), dx, dx.new_zeros(1, 3)]),
            torch.cat([tilt.new_zeros(1, 2), tilt, tilt.new_zeros(1, 2)]),
            torch.cat([dw.new_zeros(1), dw]),
        )

    def project(dx, tilt, dw):
        """Onto the limits, then onto the trust region: C(predictable + s d) = C* + s^2
        C(d), the cross term vanishing, so one scale s puts it on the boundary."""
        dw = dw.clamp(-OPEN, 0.0)
        dw = torch.cat([dw[:-1], dw[-1:].clamp_min(end_dw)])
        norm = torch.linalg.norm(tilt, dim=1, keepdim=True).clamp_min(1e-12)
        tilt = tilt * torch.clamp(max_tan / norm, max=1.0)
        deviation = float(_cost(*full(dx, tilt, dw)))
        if deviation > budget:
            scale = math.sqrt(budget / deviation)
            dx, tilt, dw = dx * scale, tilt * scale, dw * scale
        return dx, tilt, dw

    def observed(dx, tilt, dw):
        d_path, d_tilt, d_open = full(dx, tilt, dw)
        return x0 + d_path, _approach(d_tilt), OPEN + d_open

    def loss(dx, tilt, dw):
        x, approach, aperture = observed(dx, tilt, dw)
        features = _model_features(layout, theta, times, x, approach, aperture)
        p_true = _p_goal(features, theta, goal)
        near = torch.relu(CLEARANCE - _box_distance(field, x[1:-1]))
        return -expected_legibility(p_true, times) + PENALTY * torch.sum(near**2)

    dx, tilt, dw = project(dx, tilt, dw)
    current = float(loss(dx, tilt, dw))
    step = None
    for _ in range(iterations):
        variables = [v.clone().requires_grad_(True) for v in (dx, tilt, dw)]
        loss(*variables).backward()
        g_dx, g_tilt, g_dw = (v.grad for v in variables)
        direction = [
            inner_inverse @ g_dx,
            inner_inverse @ g_tilt / TILT_COST if cues else torch.zeros_like(g_tilt),
            free_inverse @ g_dw / APERTURE_COST if cues else torch.zeros_like(g_dw),
        ]
        size = float(_cost(*full(*direction)))  # the step's length in the metric, squared
        if size <= 1e-18:
            break
        if step is None:  # the first step moves a tenth of the trust region
            step = 0.1 * math.sqrt(budget / size)
        for _ in range(12):
            moved = (v - step * d for v, d in zip((dx, tilt, dw), direction, strict=True))
            candidate = project(*moved)
            value = float(loss(*candidate))
            if value < current:
                (dx, tilt, dw), gained, current = candidate, current - value, value
                step *= 1.5
                break
            step *= 0.5
        else:
            break  # no step improves it: a local optimum
        if gained < TOLERANCE:
            break
    with torch.no_grad():
        x, approach, aperture = observed(dx, tilt, dw)
        snippet = Snippet(base.times, x.numpy(), approach.numpy(), aperture.numpy())
        cost_ratio = 1.0 + float(_cost(*full(dx, tilt, dw))) / best_cost
        clearance = float(_box_distance(field, x[1:-1]).min())
        features = _model_features(layout, theta, times, x, approach, aperture)
        value = float(expected_legibility(_p_goal(features, theta, goal), times))
    return Motion(snippet, cost_ratio, clearance, value)


# the observer a robot assumes with no model of this user: the path alone (HRI 2013)
POSITION_ONLY = Theta(np.array([1.0, 0.0, 0.0]), np.array(10.0), np.array(0.5))
POOL_TRUST_REGIONS = {"legible_small": 0.1, "legible_large": 0.25}


def pool_paths(
    layout: Layout, fields: list[BoxField]
) -> dict[tuple[int, str], tuple[np.ndarray, np.ndarray]]:
    """The query pool's paths (learners/legibility/queries.py PATHS) for every goal: the predictable
    line and the position-only legible paths at two trust-region sizes; `fields[g]` is
    the scene without goal g."""
    paths = {}
    for goal in range(len(layout.goals)):
        base = predictable(layout, goal)
        paths[(goal, "predictable")] = (base.times, base.positions)
        for name, epsilon in POOL_TRUST_REGIONS.items():
            motion = generate(layout, goal, POSITION_ONLY, fields[goal], epsilon, cues=False)
            paths[(goal, name)] = (motion.snippet.times, motion.snippet.positions)
    return paths
