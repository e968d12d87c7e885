"""Simulated teleoperators: a model of people steering the hand with a 3-axis joystick.

Each user has a strategy for the route (direct, one axis at a time, over, around), a speed,
noisy and hesitant input, and the habits of a person on a mode-switching joystick: the stick
moves the hand *or* turns it, and switching between the two takes a moment. They cruise
between waypoints, slow down where they must stop, turn the hand at the pregrasp, move in
and close the gripper when they judge they are there.

Toward assistance they behave as people do: when the robot carries them toward their goal
they go along (dropping the rest of their detour); when it pulls them somewhere else they
push back, after a reaction time, by exaggerating their input against the pull.

Every parameter and its range is in `sample_user`; docs/simulated-users.md explains them.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from itertools import permutations

import numpy as np

from learners.assist.policy import approach_target, closest_grasp
from learners.base.geometry import quat_angle, rotation_error
from learners.base.goals import Grasp
from learners.base.scene import Box, Scene
from learners.intent.features import FEATURE_NAMES, validate_weights
from learners.intent.routes import RouteCost, waypoints_of
from protocols.teleop import Observation, UserInput

STRATEGIES: tuple[str, ...] = ("direct", "axis", "over", "around")
DEVICE_MAX_SPEED = 0.25
DEVICE_MAX_TURN = 1.0
WAYPOINT_RADIUS = 0.03
HAND_CLEARANCE = 0.07
MIN_SPEED = 0.015
TURN_OVERSHOOT = 0.5
DRIFT_LIMIT = 0.03
OVER_MAX_HEIGHT = 0.48  # people going over stay where the arm still reaches


@dataclass(frozen=True)
class UserParams:
    strategy: str
    speed: float
    angular_speed: float
    noise: float
    noise_time: float
    hesitation_rate: float
    hesitation_s: float
    reaction_s: float
    counter_gain: float
    switch_s: float
    position_tolerance: float
    angle_tolerance: float
    slow_radius: float
    axis_order: str
    detour: float
    detour_side: float


def sample_user(strategy: str, rng: np.random.Generator) -> UserParams:
    """A user of a strategy with individual speed, noise and habits drawn from rng."""
    if strategy not in STRATEGIES:
        raise ValueError(f"unknown strategy {strategy!r}; choose one of {', '.join(STRATEGIES)}")
    orders = ["".join(p) for p in permutations("xy")]
    return UserParams(
        strategy=strategy,
        speed=float(rng.uniform(0.08, 0.14)),
        angular_speed=float(rng.uniform(0.5, 0.8)),
        noise=float(rng.uniform(0.10, 0.25)),
        noise_time=0.3,
        hesitation_rate=float(rng.uniform(0.05, 0.2)),
        hesitation_s=float(rng.uniform(0.2, 0.6)),
        reaction_s=float(rng.uniform(0.2, 0.4)),
        counter_gain=float(rng.uniform(0.8, 1.5)),
        switch_s=float(rng.uniform(0.4, 0.8)),
        position_tolerance=0.01,
        angle_tolerance=math.radians(8.0),
        slow_radius=0.06,
        axis_order=orders[int(rng.integers(len(orders)))],
        detour=float(rng.uniform(0.10, 0.18)),
        detour_side=float(rng.choice([-1.0, 1.0])),
    )


# Hidden cost weights per strategy, in the order of learners.intent.features.FEATURE_NAMES
# (length, dx, dy, dz, low, rotation, diagonal): what makes that strategy's routes the
# cheapest among the clear ones (learners/intent/routes.py).
STRATEGY_WEIGHTS: dict[str, tuple[float, ...]] = {
    "direct": (1.0, 0.0, 0.0, 0.0, 0.0, 0.05, 0.0),  # the shortest clear route
    "axis": (0.2, 0.8, 0.8, 0.8, 0.0, 0.05, 2.0),  # pays for every off-axis move
    "over": (1.0, 0.0, 0.0, 0.0, 3.0, 0.05, 0.0),  # pays for being low: stays high
    "around": (1.0, 0.0, 0.0, 3.0, 0.0, 0.05, 0.0),  # pays for moving up and down
}
WEIGHT_SPREAD = 0.25  # each weight times exp(N(0, spread^2))
WEIGHT_FLOOR = 0.05  # the weights a strategy does not use are uniform in [0, floor]


def sample_true_weights(strategy: str, rng: np.random.Generator) -> np.ndarray:
    """Hidden weights for one user of a strategy, drawn around the strategy's own."""
    if strategy not in STRATEGY_WEIGHTS:
        raise ValueError(f"unknown strategy {strategy!r}; choose one of {', '.join(STRATEGIES)}")
    prototype = np.array(STRATEGY_WEIGHTS[strategy])
    spread = np.exp(WEIGHT_SPREAD * rng.standard_normal(len(FEATURE_NAMES)))
    unused = rng.uniform(0.0, WEIGHT_FLOOR, len(FEATURE_NAMES))
    return np.where(prototype > 0, prototype * spread, unused)


def segment_hits_box(a: np.ndarray, b: np.ndarray, box: Box, inflate: float) -> bool:
    """Whether the segment a-b passes through an axis-aligned box grown by `inflate`."""
    low = box.center - box.half_extents - inflate
    high = box.center + box.half_extents + inflate
    d = b - a
    t0, t1 = 0.0, 1.0
    for k in range(3):
        if abs(d[k]) < 1e-12:
            if a[k] < low[k] or a[k] > high[k]:
                return False
            continue
        lo, hi = sorted(((low[k] - a[k]) / d[k], (high[k] - a[k]) / d[k]))
        t0, t1 = max(t0, lo), min(t1, hi)
        if t0 > t1:
            return False
    return True


def _blocked(a: np.ndarray, b: np.ndarray, obstacles: tuple[Box, ...]) -> Box | None:
    for box in obstacles:
        if segment_hits_box(a, b, box, HAND_CLEARANCE):
            return box
    return None


def plan_route(
    params: UserParams, start: np.ndarray, pregrasp: np.ndarray, obstacles: tuple[Box, ...]
) -> list[np.ndarray]:
    """Waypoints from `start` to `pregrasp` (the last one) in the user's style."""
    top = max([box.center[2] + box.half_extents[2] for box in obstacles], default=0.0)
    safe_height = top + HAND_CLEARANCE + 0.03
    strategy = params.strategy
    if strategy == "direct":
        wall = _blocked(start, pregrasp, obstacles)
        if wall is None:
            return [pregrasp]
        via = 0.5 * (start + pregrasp)
        via[0] = wall.center[0]
        via[2] = max(via[2], safe_height)
        return [via, pregrasp]
    if strategy == "axis":
        route, here = [], start.copy()
        if _blocked(start, pregrasp, obstacles) is not None and here[2] < safe_height:
            here = here.copy()
            here[2] = safe_height
            route.append(here)
        axes = ("z", *params.axis_order) if pregrasp[2] > here[2] else (*params.axis_order, "z")
        for axis in axes:
            k = "xyz".index(axis)
            if abs(pregrasp[k] - here[k]) > 1e-3:
                here = here.copy()
                here[k] = pregrasp[k]
                route.append(here)
        return route or [pregrasp]
    if strategy == "over":
        height = min(OVER_MAX_HEIGHT, max(start[2], pregrasp[2], safe_height) + params.detour)
        return [
            np.array([start[0], start[1], height]),
            np.array([pregrasp[0], pregrasp[1], height]),
            pregrasp,
        ]
    # around: a lateral detour; beside the obstacle's end when there is one in the way
    wall = _blocked(start, pregrasp, obstacles)
    if wall is not None:
        side = math.copysign(1.0, pregrasp[1] - wall.center[1]) or params.detour_side
        y = wall.center[1] + side * (wall.half_extents[1] + HAND_CLEARANCE + params.detour / 3)
        via = np.array([wall.center[0], y, 0.5 * (start[2] + pregrasp[2])])
        return [via, pregrasp]
    d = pregrasp - start
    lateral = np.array([-d[1], d[0], 0.0])
    lateral /= np.linalg.norm(lateral) + 1e-12
    via = 0.5 * (start + pregrasp) + params.detour_side * params.detour * lateral
    return [via, pregrasp]


@dataclass
class _Memory:
    """What the user saw of the robot, kept for the reaction delay."""

    actual: deque = field(default_factory=deque)
    intended: deque = field(default_factory=deque)


class SimulatedUser:
    """One person steering toward `goal`, optionally heading for `decoy` first and changing
    their mind once `switch_fraction` of the way there: a Teleoperator
    (protocols/teleop.py), for one episode."""

    def __init__(
        self,
        params: UserParams,
        scene: Scene,
        goal: int,
        rng: np.random.Generator,
        dt: float = 0.01,
        decoy: int | None = None,
        switch_fraction: float = 0.45,
    ):
        if not 0 <= goal < len(scene.objects):
            raise ValueError(f"goal {goal} not in a scene of {len(scene.objects)} objects")
        if decoy is not None and (decoy == goal or not 0 <= decoy < len(scene.objects)):
            raise ValueError(f"decoy {decoy} must be another object of the scene")
        self.params = params
        self.scene = scene
        self.goals = scene.goal_set()
        self.goal = goal
        self.decoy = decoy
        self.switch_fraction = switch_fraction
        self.rng = rng
        self.dt = dt
        self.delay_ticks = max(1, round(params.reaction_s / dt))
        self.noise = np.zeros(6)
        self.mode = "translate"
        self.busy_until = 0.0
        self.going_along_since: float | None = None
        self.memory = _Memory()
        self.heading_for: int | None = None
        self.route: list[np.ndarray] = []

    def _choose_grasp(self, goal: int, position: np.ndarray, orientation: np.ndarray) -> Grasp:
        """People pick the grasp that is near and needs little turning of the hand."""
        return closest_grasp(self.goals, goal, position, orientation)

    def _head_for(self, goal: int, position: np.ndarray, orientation: np.ndarray) -> None:
        self.heading_for = goal
        self.grasp = self._choose_grasp(goal, position, orientation)
        self.route = plan_route(self.params, position, self.grasp.pregrasp, self.scene.obstacles)
        self.route_start = position.copy()
        self.stage = "route"

    def _switch_mode(self, mode: str, now: float) -> bool:
        """Change between moving and turning; True while the switch is still under way."""
        if self.mode != mode:
            self.mode = mode
            self.busy_until = now + self.params.switch_s
        return now < self.busy_until

    def _noisy(self, linear: np.ndarray, angular: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        p = self.params
        decay = self.dt / p.noise_time
        self.noise += -decay * self.noise + math.sqrt(2 * decay) * self.rng.standard_normal(6)
        linear = linear + p.noise * float(np.linalg.norm(linear)) * self.noise[:3]
        angular = angular + p.noise * float(np.linalg.norm(angular)) * self.noise[3:]
        return _clip(linear, DEVICE_MAX_SPEED), _clip(angular, DEVICE_MAX_TURN)

    def act(self, seen: Observation) -> UserInput:
        """The joystick input for this tick, given what the user sees of the hand."""
        now, position, orientation = seen.time, seen.position, seen.orientation
        velocity = seen.linear_velocity
        p = self.params
        if self.heading_for is None:
            self._head_for(self.goal if self.decoy is None else self.decoy, position, orientation)
        elif self.heading_for == self.decoy and self._progress(position) >= self.switch_fraction:
            self._head_for(self.goal, position, orientation)
        zero = np.zeros(3)
        if now < self.busy_until:
            return self._remember(velocity, zero, UserInput(zero, zero))
        if self.rng.random() < p.hesitation_rate * self.dt:
            self.busy_until = now + self.rng.exponential(p.hesitation_s)
            return self._remember(velocity, zero, UserInput(zero, zero))

        grasp = self.grasp
        angle = quat_angle(orientation, grasp.orientation)
        if self.stage == "route":
            self._maybe_go_along(now, position, velocity)
            target = self.route[0]
            distance = float(np.linalg.norm(target - position))
            last = len(self.route) == 1
            carried_in = last and approach_target(position, grasp) is grasp.position
            if (last and distance < 0.01) or carried_in:
                self._start_turn(position)
            elif not last and distance < WAYPOINT_RADIUS:
                self.route.pop(0)
                target = self.route[0]
            if self.stage == "route":
                return self._move(now, position, velocity, target, stop=last)
        if self.stage == "turn":
            inside = approach_target(position, grasp) is grasp.position
            if not inside and np.linalg.norm(position - self.turn_from) > DRIFT_LIMIT:
                # Pulled away while turning: stop turning and steer back first.
                self.stage, self.route = "route", [grasp.pregrasp]
                return self._remember(velocity, zero, UserInput(zero, zero))
            if self._at_another_grasp(position, orientation):
                return UserInput(zero, zero, close=True)
            if angle <= TURN_OVERSHOOT * p.angle_tolerance:
                self.stage = "approach"
            else:
                if self._switch_mode("rotate", now):
                    return self._remember(velocity, zero, UserInput(zero, zero))
                error = rotation_error(orientation, grasp.orientation)
                rate = p.angular_speed * min(1.0, angle / 0.2)
                angular = error / (np.linalg.norm(error) + 1e-12) * rate
                _, ang = self._noisy(zero, angular)
                return self._remember(velocity, zero, UserInput(zero, ang))
        # approach: move in along the grasp's approach; close once there and aligned
        target = approach_target(position, grasp)
        distance = float(np.linalg.norm(grasp.position - position))
        if distance <= p.position_tolerance:
            if angle > p.angle_tolerance and not self._at_another_grasp(position, orientation):
                self._start_turn(position)
                return self._remember(velocity, zero, UserInput(zero, zero))
            return UserInput(zero, zero, close=True)
        return self._move(now, position, velocity, target, stop=True)

    def _start_turn(self, position: np.ndarray) -> None:
        """Turn the hand where it is. The drift that makes them stop turning is counted from
        here: counted from the pregrasp, a turn begun at the edge of the approach cone (where
        the robot carried them in) would end at once, and the mode switches back and forth
        would repeat until the time ran out."""
        self.stage = "turn"
        self.turn_from = position.copy()

    def _at_another_grasp(self, position: np.ndarray, orientation: np.ndarray) -> bool:
        """The robot has brought the hand onto another grasp of the same object (within the
        user's tolerances): a person takes the object that way rather than turn away."""
        p = self.params
        return any(
            np.linalg.norm(g.position - position) <= p.position_tolerance
            and quat_angle(orientation, g.orientation) <= p.angle_tolerance
            for g in self.goals.goals[self.goal].grasps
        )

    def _progress(self, position: np.ndarray) -> float:
        total = float(np.linalg.norm(self.grasp.pregrasp - self.route_start))
        left = float(np.linalg.norm(self.grasp.pregrasp - position))
        return 1.0 - left / max(total, 1e-6)

    def _move(self, now, position, velocity, target, stop: bool) -> UserInput:
        p = self.params
        zero = np.zeros(3)
        if self._switch_mode("translate", now):
            return self._remember(velocity, zero, UserInput(zero, zero))
        offset = target - position
        distance = float(np.linalg.norm(offset))
        speed = p.speed
        if stop:
            speed = max(MIN_SPEED, min(speed, p.speed * distance / p.slow_radius))
        intended = offset / (distance + 1e-12) * speed
        command = intended
        seen_actual = self.memory.actual[0] if self.memory.actual else velocity
        seen_intended = self.memory.intended[0] if self.memory.intended else intended
        pulled = float(np.linalg.norm(seen_actual - seen_intended))
        if pulled > 0.3 * p.speed and _cosine(seen_actual, offset) < 0.5:
            command = intended + p.counter_gain * (seen_intended - seen_actual)
        linear, _ = self._noisy(command, zero)
        return self._remember(velocity, intended, UserInput(linear, zero))

    def _maybe_go_along(self, now: float, position: np.ndarray, velocity: np.ndarray) -> None:
        """Drop the rest of the detour once the robot has been taking them to their goal."""
        if len(self.route) <= 1:
            return
        pre = self.grasp.pregrasp
        seen_actual = self.memory.actual[0] if self.memory.actual else velocity
        seen_intended = self.memory.intended[0] if self.memory.intended else velocity
        assisted = float(np.linalg.norm(seen_actual - seen_intended)) > 0.3 * self.params.speed
        toward = _cosine(seen_actual, pre - position) > 0.8
        if not (assisted and toward):
            self.going_along_since = None
            return
        if self.going_along_since is None:
            self.going_along_since = now
        waited = now - self.going_along_since >= self.params.reaction_s
        if waited and _blocked(position, pre, self.scene.obstacles) is None:
            self.route = [pre]

    def _remember(self, velocity: np.ndarray, intended: np.ndarray, out: UserInput) -> UserInput:
        self.memory.actual.append(np.asarray(velocity, dtype=float))
        self.memory.intended.append(np.asarray(intended, dtype=float))
        while len(self.memory.actual) > self.delay_ticks:
            self.memory.actual.popleft()
            self.memory.intended.popleft()
        return out


def _clip(v: np.ndarray, limit: float) -> np.ndarray:
    n = float(np.linalg.norm(v))
    return v * (limit / n) if n > limit else v


def _cosine(a: np.ndarray, b: np.ndarray) -> float:
    na, nb = float(np.linalg.norm(a)), float(np.linalg.norm(b))
    if na < 1e-9 or nb < 1e-9:
        return 1.0
    return float(a @ b) / (na * nb)


class WeightedUser(SimulatedUser):
    """A simulated user whose route comes from hidden cost weights: the cheapest clear route
    (learners/intent/routes.py) to the cheapest grasp of the goal, then driven with the same hands
    as everyone else (speed, noise, hesitation, pushing back). The weights are the oracle
    the learner is compared with."""

    def __init__(
        self,
        params: UserParams,
        scene: Scene,
        goal: int,
        rng: np.random.Generator,
        weights: np.ndarray,
        dt: float = 0.01,
        decoy: int | None = None,
        switch_fraction: float = 0.45,
    ):
        super().__init__(params, scene, goal, rng, dt, decoy, switch_fraction)
        self.weights = validate_weights(weights)
        self.cost = RouteCost(self.weights, self.goals, scene.obstacles)
        self.shape = ""

    def _head_for(self, goal: int, position: np.ndarray, orientation: np.ndarray) -> None:
        first = int(self.goals.starts[goal])
        indices = range(first, first + len(self.goals.goals[goal].grasps))
        grasp, shape, points = self.cost.best_route(position, orientation, indices)
        self.heading_for = goal
        self.grasp = self.goals.grasp(goal, grasp - first)
        self.shape = self.cost.names[shape]
        self.route = waypoints_of(points[:-1])[1:] or [self.grasp.pregrasp]
        self.route_start = position.copy()
        self.stage = "route"
