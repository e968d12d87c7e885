"""Assistance by hindsight optimisation (Javdani, Srinivasa & Bagnell, RSS 2015; Javdani et
al., IJRR 2018): act to lower the expected cost-to-go under the whole goal belief, where
policy blending acts only for the goal predicted, and only as its confidence allows.

Shared autonomy as a POMDP over the user's goal g, solved in hindsight (as if g would be
revealed after this step), gives the action

    a* = argmin_a  sum_g b(g) Q_g(x, a, u)
    Q_g(x, a, u) = c dt + T_g(x + a dt) + dt / (2 k) (|a_v - u_v|^2 / v^2 + |a_w - u_w|^2 / w^2)
    T_g(x)       = sqrt(t_v^2 + t_w^2),  t_v = H_delta(d_g) / v,  t_w = H_eps(theta_g) / w
    H_delta(d)   = d^2 / (2 delta) for d <= delta, d - delta / 2 beyond   (Huber)

b is the eq. 2 posterior the blending modes use (the learned user's too). T_g is the time
left to goal g's grasp set, moving (d_g, at speed v) and turning (theta_g, at rate w) at
once: d_g is the way left to its nearest grasp (nearest as P counts it,
learners/assist/policy.py `closest_grasp`), by way of the pregrasp and then in, or along the
shortest clear route where the predictor knows the obstacles (learners/intent/routes.py);
theta_g the angle to that grasp's orientation. Beyond delta a constant cost per step (the
linear part of H), within it a distance-based term near the goal (the quadratic part); the
last term is the penalty for deviating from the user's input u (linear part v, angular w),
and k (the spec's gain) is how far the robot may deviate. v, w, delta = v / gain and eps =
w / gain are P's caps and proportional regions (`TwistLimits`), so with all belief on one
goal, nothing to turn and no input, the robot goes as P does.

First order, as in the papers: T_g linearised at x, the minimiser is closed form,

    a*_v = u_v + k v sum_g b(g) (t_v / T_g) min(1, d_g / delta) e_g
    a*_w = u_w + k w sum_g b(g) (t_w / T_g) min(1, theta_g / eps) n_g

(e_g the unit direction along the way to g, n_g the axis to turn about), each part's speed
capped at max(cap, |u|): the quadratic is isotropic in each part, so the constrained
minimiser is a* scaled onto the ball. A far goal's turn costs no time while the way there
is longer (t_w / T_g is small), so the robot does not turn the hand toward a goal the hand
has yet to reach. Where this differs from the papers is in docs/science.md.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from learners.assist.policy import TURN_COST, TwistLimits
from learners.base.geometry import error_quats
from learners.base.goals import PREGRASP_DISTANCE, GoalSet
from learners.intent.routes import (
    RouteCost,
    in_approach,
    open_routes,
    route_feasible,
    route_points,
)

HINDSIGHT = "hindsight"
DEFAULT_GAIN = 1.0
P_LIMITS = TwistLimits()


@dataclass(frozen=True)
class Hindsight:
    """The hindsight mode of the assistance tick: a spec (`hindsight[:GAIN]`), no state.
    `gain` is k: the robot's own speed toward a sure goal, as a fraction of P's speed cap."""

    name: str = HINDSIGHT
    gain: float = DEFAULT_GAIN
    yields: bool = False  # it never gives way: the user's input is always in the command

    def __post_init__(self) -> None:
        if not (math.isfinite(self.gain) and 0.0 < self.gain <= 1.0):
            raise ValueError(f"hindsight's gain must be in (0, 1], got {self.gain}")

    def confidence_of(self, posterior: np.ndarray) -> float:
        """What is shown as the belief's confidence: its top probability (the action does not
        read it: it weighs every goal by its probability)."""
        return float(posterior.max())

    def act(
        self, ways: Ways, posterior: np.ndarray, user_twist: np.ndarray, limits: TwistLimits
    ) -> tuple[np.ndarray, np.ndarray]:
        """The command a* and the robot's part of it (a* minus the user's part, after the cap).
        Moving and turning as the rows of (2, G) arrays: few numpy calls, it runs every tick."""
        near, caps = _regions(limits)
        value, slope = huber(ways.left, near)
        spent = value / caps  # t_v, t_w
        total = np.sqrt(np.einsum("kg,kg->g", spent, spent))
        total[total <= 0.0] = 1.0
        weights = spent * slope * (posterior / total)
        robot = np.einsum("kg,kgj->kj", weights, ways.unit).reshape(6)
        robot[:3] *= self.gain * limits.linear_speed
        robot[3:] *= self.gain * limits.angular_speed
        user = np.asarray(user_twist, dtype=float)
        command = user + robot
        for part, cap in ((slice(0, 3), limits.linear_speed), (slice(3, 6), limits.angular_speed)):
            speed = math.sqrt(float(command[part] @ command[part]))
            limit = max(cap, math.sqrt(float(user[part] @ user[part])))
            if speed > limit:
                scale = limit / speed
                command[part] *= scale
                robot[part] *= scale
        return command, robot


def _regions(limits: TwistLimits) -> tuple[np.ndarray, np.ndarray]:
    """P's proportional regions (delta, eps) and caps (v, w), as (2, 1) columns."""
    key = (limits.linear_speed, limits.linear_gain, limits.angular_speed, limits.angular_gain)
    cached = _REGIONS.get(key)
    if cached is None:
        caps = np.array([[limits.linear_speed], [limits.angular_speed]])
        gains = np.array([[limits.linear_gain], [limits.angular_gain]])
        cached = _REGIONS[key] = (caps / gains, caps)
    return cached


_REGIONS: dict[tuple, tuple[np.ndarray, np.ndarray]] = {}


def hindsight_from_spec(spec: str) -> Hindsight:
    """`hindsight` or `hindsight:GAIN`; ValueError for anything else of that name."""
    parts = spec.split(":")
    if parts[0] != HINDSIGHT or len(parts) > 2:
        raise ValueError(f"{spec!r}: hindsight's spec is {HINDSIGHT}[:GAIN], GAIN in (0, 1]")
    if len(parts) == 1:
        return Hindsight()
    if parts[1] == "yield":
        raise ValueError(f"{spec!r}: hindsight does not yield; the user's input is always in full")
    try:
        gain = float(parts[1])
    except ValueError:
        raise ValueError(f"hindsight's gain must be a number in (0, 1], in {spec!r}") from None
    return Hindsight(spec, gain)


@dataclass(frozen=True)
class Ways:
    """Per goal, from the hand now, moving and turning as rows: `left` (2, G) the way left
    (m) and the angle left to the grasp's orientation (rad); `unit` (2, G, 3) the way's unit
    direction and the unit axis to turn about."""

    left: np.ndarray
    unit: np.ndarray | None = None  # (what a check of the objective alone leaves out)


class GoalWays:
    """The ways to a scene's goals, for the hindsight action: straight by way of each
    grasp's pregrasp, or (given the predictor's `routes`) along the shortest clear route.
    Few numpy calls on small arrays: it runs every tick."""

    def __init__(self, goals: GoalSet, routes: RouteCost | None = None):
        self.goals = goals
        self.routes = routes
        grasps = [gr for goal in goals.goals for gr in goal.grasps]
        self.pregrasps = np.array([gr.pregrasp for gr in grasps])
        self.approaches = np.array([gr.approach for gr in grasps])
        self.back = self.goals.positions - self.pregrasps  # pregrasp -> grasp
        self.leg = np.linalg.norm(self.back, axis=1)
        counts = np.diff([*goals.starts, len(grasps)])
        self.goal_of = np.repeat(np.arange(len(goals)), counts)
        # every goal with as many grasps: each goal's nearest by one argmin over rows
        self.rows = int(counts[0]) if np.all(counts == counts[0]) else None

    def __call__(self, position: np.ndarray, orientation: np.ndarray) -> Ways:
        goals = self.goals
        to_grasps = goals.positions - position
        distances = np.sqrt(np.einsum("ij,ij->i", to_grasps, to_grasps))
        score = distances + (2.0 * TURN_COST) * np.arccos(
            np.minimum(1.0, np.abs(goals.quats @ orientation))
        )
        if self.rows is not None:
            chosen = goals.starts + score.reshape(-1, self.rows).argmin(axis=1)
        else:
            chosen = np.lexsort((score, self.goal_of))[goals.starts]
        left = np.empty((2, len(chosen)))
        unit = np.empty((2, len(chosen), 3))
        if self.routes is None:
            self._straight(to_grasps[chosen], distances[chosen], chosen, left[0], unit[0])
        else:
            left[0], unit[0] = self._routed(position, chosen)
        turns = error_quats(orientation, goals.quats[chosen])
        sin_half = np.sqrt(np.einsum("ij,ij->i", turns[:, :3], turns[:, :3]))
        left[1] = 2.0 * np.arctan2(sin_half, turns[:, 3])
        sin_half[sin_half <= 1e-12] = 1.0
        np.divide(turns[:, :3], sin_half[:, None], out=unit[1])
        return Ways(left, unit)

    def _straight(
        self,
        to_grasp: np.ndarray,
        grasp_distance: np.ndarray,
        chosen: np.ndarray,
        distance: np.ndarray,
        direction: np.ndarray,
    ) -> None:
        """As P goes: inside the grasp's approach cone straight in, else to its pregrasp
        (`to_grasp`: from the hand to each chosen grasp); into `distance`, `direction`."""
        along = np.einsum("ij,ij->i", to_grasp, self.approaches[chosen])
        reach = 0.25 * along + 0.01
        inside = (along >= 0.0) & (along <= PREGRASP_DISTANCE * 1.5)
        inside &= grasp_distance * grasp_distance - along * along <= reach * reach
        outside = ~inside
        offset = to_grasp - self.back[chosen] * outside[:, None]
        length = np.sqrt(np.einsum("ij,ij->i", offset, offset))
        np.add(length, self.leg[chosen] * outside, out=distance)
        length[length <= 1e-9] = 1.0
        np.divide(offset, length[:, None], out=direction)

    def _routed(self, position: np.ndarray, chosen: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Along the shortest clear route to each chosen grasp (in its approach: straight in)."""
        routes = self.routes
        grasps = self.goals.positions[chosen]
        pregrasps = self.pregrasps[chosen]
        points = route_points(position[None], pregrasps, grasps, routes.obstacles)[0]
        steps = np.linalg.norm(np.diff(points, axis=-2), axis=-1)  # (G, S, POINTS - 1)
        length = steps.sum(-1)
        if routes.obstacles:
            clear = open_routes(route_feasible(points, routes.obstacles))
            length = np.where(clear, length, np.inf)
        shape = np.argmin(length, axis=1)
        rows = np.arange(len(chosen))
        # the first point of the route more than a millimetre from the hand
        moved = np.cumsum(steps[rows, shape], axis=1) > 1e-3
        target = points[rows, shape, np.argmax(moved, axis=1) + 1]
        inside = in_approach(position[None], pregrasps, self.approaches[chosen])[0]
        offset = np.where(inside[:, None], grasps, target) - position
        to_target = np.linalg.norm(offset, axis=1)
        direction = offset / np.where(to_target > 1e-9, to_target, 1.0)[:, None]
        return np.where(inside, to_target, length[rows, shape]), direction


def huber(distance: np.ndarray, near) -> tuple[np.ndarray, np.ndarray]:
    """H(d) (d^2 / (2 near) within `near`, d - near / 2 beyond: the value's shape) and its
    slope H'(d) = min(1, d / near), from one minimum (no where: this runs every tick)."""
    within = np.minimum(distance, near)
    return within * (0.5 * within / near) + distance - within, within / near


def times(ways: Ways, limits: TwistLimits) -> np.ndarray:
    """Per goal, t_v and t_w (as rows): the time to move the way left and to turn the angle
    left."""
    near, caps = _regions(limits)
    shape = (2,) + (1,) * (ways.left.ndim - 1)  # rows (2, G) or (2, ..., G)
    return huber(ways.left, near.reshape(shape))[0] / caps.reshape(shape)


def expected_q(
    posterior: np.ndarray,
    ways_after: Ways,
    action: np.ndarray,
    user: np.ndarray,
    dt: float,
    gain: float = DEFAULT_GAIN,
    limits: TwistLimits = P_LIMITS,
) -> np.ndarray:
    """sum_g b(g) Q_g(x, a, u) up to the step cost (constant in a), for actions (..., 6)
    whose ways left after dt are `ways_after` (`left` (2, ..., G)): what the first-order
    action minimises, for checking it against a search."""
    moving, turning = times(ways_after, limits)
    value = np.sqrt(moving * moving + turning * turning) @ posterior
    off = np.asarray(action) - user
    deviation = np.sum(off[..., :3] ** 2, axis=-1) / limits.linear_speed**2
    deviation += np.sum(off[..., 3:] ** 2, axis=-1) / limits.angular_speed**2
    return value + dt / (2.0 * gain) * deviation
