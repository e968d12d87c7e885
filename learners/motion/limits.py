"""Motion a real arm accepts: within its joints' position, velocity, acceleration and jerk
limits, both for motion made on line (a rate limiter each control step) and for motion made
before it is played (a time parameterisation, and a check that says loudly where it fails).

The rate limiter (`RateLimiter`) follows a desired joint velocity, one step at a time:

    v_wanted = clip(v_desired, -v_stop(room below), v_stop(room above))     per joint
    v       += s (v_wanted - v)
    q       += v dt

where v_stop(d) is the speed from which the joint still stops within d at BRAKE_SHARE of its
deceleration (exactly, for these Euler steps), and s in [0, 1] is the largest share of the
change that keeps every joint's acceleration s (v_wanted - v) / dt within its limit and its
change from the last step's acceleration within the jerk limit (times dt), and, given the
hand's Jacobian, the hand's translational and rotational acceleration J a within theirs (the
J' v term left out: at these speeds it is small). One s for all joints: the velocity moves
along a straight line toward what is asked, so joints that cancel each other at the hand
(the posture's pull) stay in step, and the hand's speed stays between the old one's and the
asked one's. Where no s holds the jerk limit on every joint (a step longer than the limits
can swing the acceleration across), each joint is clipped alone. The brake comes before the
shared step: a joint that the share would leave faster than its stopping bound (the share
held back by another joint or by the hand) takes, alone, the acceleration that gets it back
within the bound. The limiter plans to SHARE of the limits (VELOCITY_SHARE of the
velocities), so that the physics following it has room. Its positions, differenced at its
own step, give exactly its v, a and jerk; differenced over longer windows, averages of
those. It never stalls: it moves toward what is asked as fast as the limits allow.

Time parameterisation (`time_parameterise`): a path of joint waypoints is played on a smooth
time law s(t) (the quintic 10t^3 - 15t^4 + 6t^5: at rest at both ends, with no acceleration
there), stretched uniformly until velocity, acceleration and jerk, by finite differences on
the played samples, are all within the limits (scaling time by k divides them by k, k^2 and
k^3). `check_motion` is the judge: it raises `LimitError` naming the joint, the sample and
the ratio where any limit is passed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.interpolate import CubicSpline

BRAKE_SHARE = 0.8  # of each joint's deceleration: what the brake toward a position limit plans
SHARE = 0.9  # of the acceleration and jerk limits: what the limiter plans to
VELOCITY_SHARE = 0.99  # of the velocity limits (the physics' rounding)
# of the hand's acceleration limits: lower, since J a leaves out J' v (under the faults
# bench's extreme twists, planned at SHARE, the hand's rotation reached 1.01 of its limit)
HAND_SHARE = 0.8
LIMIT_TOLERANCE = 1e-6  # rounding: a ratio this far over 1 is not a violation


class LimitError(ValueError):
    """A motion that the arm's limits do not admit."""


@dataclass(frozen=True)
class JointLimits:
    """One arm's limits per joint: positions (rad), velocity, acceleration, jerk."""

    lower: np.ndarray
    upper: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray
    jerk: np.ndarray


def stopping_speed(room: np.ndarray, deceleration: np.ndarray, dt: float) -> np.ndarray:
    """The largest speed from which Euler steps of `dt` at `deceleration` stop within `room`:
    v with v dt (1 + 2 + ... + n) <= room, n = v / (a dt), i.e. v (v / a + dt) / 2 <= room."""
    half = 0.5 * dt
    return deceleration * (np.sqrt(half * half + 2.0 * np.maximum(room, 0.0) / deceleration) - half)


class RateLimiter:
    """The joints' commanded position, velocity and acceleration, stepped toward a desired
    velocity within the limits (the module's docstring gives the filter)."""

    def __init__(
        self,
        limits: JointLimits,
        margin: float = 0.0,
        hand_acceleration: tuple[float, float] = (np.inf, np.inf),
    ):
        """`margin`: the brake stops this far inside each position limit;
        `hand_acceleration`: the hand's translational (m/s^2) and rotational (rad/s^2) limits,
        held where `step` is given the hand's Jacobian."""
        self.limits = limits
        self.hand_acceleration = tuple(HAND_SHARE * a for a in hand_acceleration)
        self.low = limits.lower + margin
        self.high = limits.upper - margin
        self.brake = limits.acceleration * BRAKE_SHARE
        self.acceleration = limits.acceleration * SHARE
        self.jerk = limits.jerk * SHARE
        self.velocity = limits.velocity * VELOCITY_SHARE
        # the same, as floats, for `step`
        self._low, self._high = self.low.tolist(), self.high.tolist()
        self._lower, self._upper = limits.lower.tolist(), limits.upper.tolist()
        self._brake, self._accel = self.brake.tolist(), self.acceleration.tolist()
        self._jerk, self._velocity = self.jerk.tolist(), self.velocity.tolist()
        self.reset(np.clip((limits.lower + limits.upper) / 2, self.low, self.high))

    def reset(self, positions: np.ndarray) -> None:
        """At `positions`, at rest."""
        self.q = np.array(positions, dtype=float)
        self.v = np.zeros_like(self.q)
        self.a = np.zeros_like(self.q)

    def restore(self, q: np.ndarray, v: np.ndarray, a: np.ndarray) -> None:
        self.q, self.v, self.a = q.copy(), v.copy(), a.copy()

    def stopping_bounds(self, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """The fastest each joint may go down and up now and still stop before its limits."""
        down = stopping_speed(self.q - self.low, self.brake, dt)
        up = stopping_speed(self.high - self.q, self.brake, dt)
        return np.minimum(down, self.velocity), np.minimum(up, self.velocity)

    def step(self, desired: np.ndarray, dt: float, jacobian: np.ndarray | None = None) -> bool:
        """One step of `dt` toward the desired velocities (the hand's acceleration held too
        where its 6 x n `jacobian` is given, linear rows first); False where a joint had to
        be stopped at its position limit (it came too fast to brake: the arm was pushed).
        In plain floats: it runs every physics step of every world, and for seven joints a
        numpy call costs more than the arithmetic (the same operations as the arrays'
        `stopping_bounds`, in the same order, so the same numbers)."""
        q0, v0, a0 = self.q.tolist(), self.v.tolist(), self.a.tolist()
        wish = desired.tolist() if isinstance(desired, np.ndarray) else list(desired)
        half = 0.5 * dt
        down, up, full, low, high = [], [], [], [], []
        for j, (q, v, a) in enumerate(zip(q0, v0, a0, strict=True)):
            brake, cap, most = self._brake[j], self._velocity[j], self._accel[j]
            d = brake * (math.sqrt(half * half + 2.0 * max(q - self._low[j], 0.0) / brake) - half)
            u = brake * (math.sqrt(half * half + 2.0 * max(self._high[j] - q, 0.0) / brake) - half)
            d, u = min(d, cap), min(u, cap)
            down.append(d)
            up.append(u)
            full.append((min(max(wish[j], -d), u) - v) / dt)
            swing = self._jerk[j] * dt
            high.append(min(most, a + swing))
            low.append(max(-most, a - swing))
        moving = [f != 0.0 for f in full]
        if any(moving):
            top, bottom = math.inf, -math.inf
            for f, lo, hi, m in zip(full, low, high, moving, strict=True):
                if m:
                    to_high, to_low = hi / f, lo / f
                    top = min(top, max(to_high, to_low))
                    bottom = max(bottom, min(to_high, to_low))
            if jacobian is not None:
                rates = np.array(full)
                linear, angular = jacobian[:3] @ rates, jacobian[3:] @ rates
                top = min(
                    top,
                    self.hand_acceleration[0] / max(math.sqrt(linear @ linear), 1e-12),
                    self.hand_acceleration[1] / max(math.sqrt(angular @ angular), 1e-12),
                )
            share = min(1.0, top)
            # where no one share holds every joint's jerk: each joint alone
            if max(0.0, bottom) > share:
                acceleration = [
                    min(max(f, lo), hi) for f, lo, hi in zip(full, low, high, strict=True)
                ]
            else:
                acceleration = [share * f for f in full]
        else:
            acceleration = [0.0] * len(full)
        moved_q, moved_v = [], []
        held = True
        for j, (q, v, a) in enumerate(zip(q0, v0, a0, strict=True)):
            lo, hi = low[j], high[j]
            # a joint that needs no change keeps its velocity: its acceleration goes to 0,
            # which the jerk limit allows only where the last one was small (else alone)
            if not moving[j] and abs(a) > self._jerk[j] * dt:
                acceleration[j] = min(max(0.0, lo), hi)
            # the brake comes first: a joint that the shared step would carry past its
            # stopping bound takes, alone, the acceleration that gets it back within it
            speed = v + acceleration[j] * dt
            if speed < -down[j] or speed > up[j]:
                acceleration[j] = min(max(full[j], lo), hi)
                speed = v + acceleration[j] * dt
            position = q + speed * dt
            held = held and self._lower[j] <= position <= self._upper[j]
            moved_q.append(position)
            moved_v.append(speed)
        if not held:
            moved_q = [
                min(max(p, lo), hi)
                for p, lo, hi in zip(moved_q, self._lower, self._upper, strict=True)
            ]
            moved_v = [(p - q) / dt for p, q in zip(moved_q, q0, strict=True)]
            acceleration = [(v - w) / dt for v, w in zip(moved_v, v0, strict=True)]
        self.q, self.v, self.a = np.array(moved_q), np.array(moved_v), np.array(acceleration)
        return held


DERIVATIVES = ("velocity", "acceleration", "jerk")


def _derivatives(times: np.ndarray, joints: np.ndarray):
    """(name, values) of the samples' finite-difference velocity, acceleration and jerk;
    each from the one before at the midpoints of its samples' times. A sample at the time
    of the one before (a real-clock demo's inputs that saw the same state) is left out."""
    later = np.concatenate([[True], np.diff(times) > 1e-9])
    values, stamps = joints[later], times[later]
    for name in DERIVATIVES:
        if len(values) < 2:
            return
        values = np.diff(values, axis=0) / np.diff(stamps)[:, None]
        stamps = 0.5 * (stamps[1:] + stamps[:-1])
        yield name, values


def motion_ratios(times: np.ndarray, joints: np.ndarray, limits: JointLimits) -> dict:
    """Finite-difference velocity, acceleration and jerk of sampled joints, each as its
    largest ratio to the limit over joints and samples, with where it is (sample, joint),
    and the largest distance past a position limit (rad, 0 if none)."""
    times = np.asarray(times, dtype=float)
    joints = np.asarray(joints, dtype=float)
    out = {"position_excess_rad": _excess(joints, limits)}
    out.update({name: (0.0, -1, -1) for name in DERIVATIVES})
    for name, values in _derivatives(times, joints):
        ratio = np.abs(values) / getattr(limits, name)
        sample, joint = np.unravel_index(int(np.argmax(ratio)), ratio.shape)
        out[name] = (float(ratio[sample, joint]), int(sample), int(joint))
    return out


def _excess(joints: np.ndarray, limits: JointLimits) -> float:
    if not joints.size:
        return 0.0
    return float(max(0.0, np.max(limits.lower - joints), np.max(joints - limits.upper)))


def window_figures(times: np.ndarray, joints: np.ndarray, limits: JointLimits) -> dict:
    """A run's joint samples judged against the limits, window by window (a window: two
    consecutive samples for the velocity, three for the acceleration, four for the jerk):
    how many samples lie past a position limit and the worst excess; per derivative, how
    many windows pass its limit on some joint and the largest ratio to the limit."""
    times = np.asarray(times, dtype=float)
    joints = np.asarray(joints, dtype=float).reshape(len(times), -1)
    outside = (joints < limits.lower - LIMIT_TOLERANCE) | (joints > limits.upper + LIMIT_TOLERANCE)
    out = {
        "samples": len(times),
        "position_violations": int(np.sum(np.any(outside, axis=1))) if joints.size else 0,
        "max_position_excess_rad": _excess(joints, limits),
    }
    for name in DERIVATIVES:
        out[f"{name}_violations"], out[f"max_{name}_ratio"] = 0, 0.0
    for name, values in _derivatives(times, joints):
        worst = (np.abs(values) / getattr(limits, name)).max(axis=1)
        out[f"{name}_violations"] = int(np.sum(worst > 1.0 + LIMIT_TOLERANCE))
        out[f"max_{name}_ratio"] = float(worst.max()) if worst.size else 0.0
    return out


def merged_window_figures(runs: list[dict]) -> dict:
    """`window_figures` of several runs as one: counts summed, worst values the worst."""
    out = {}
    for figures in runs:
        for key, value in figures.items():
            if key.startswith("max_"):
                out[key] = max(out.get(key, 0.0), value)
            else:
                out[key] = out.get(key, 0) + value
    return out


def check_motion(times: np.ndarray, joints: np.ndarray, limits: JointLimits, what: str) -> None:
    """Raise LimitError, saying where, if the samples pass any of the arm's limits."""
    ratios = motion_ratios(times, joints, limits)
    if ratios["position_excess_rad"] > LIMIT_TOLERANCE:
        raise LimitError(f"{what}: {ratios['position_excess_rad']:.4g} rad past a joint limit")
    for name in ("velocity", "acceleration", "jerk"):
        ratio, sample, joint = ratios[name]
        if ratio > 1.0 + LIMIT_TOLERANCE:
            raise LimitError(
                f"{what}: joint {joint + 1}'s {name} at sample {sample} is {ratio:.3g} times "
                "its limit"
            )


MAX_STRETCH = 2.0  # a motion that needs to be played this much slower than made is refused
EASE_STEP_S = 0.02  # how much a motion's first and last intervals grow at a time


class Played:
    """A sampled joint motion as a player commands it: the cubic spline through the samples,
    at rest at both ends, held within the position limits (where the spline would swing past
    a limit the joint waits at it), evaluated at the player's own clock."""

    def __init__(self, times: np.ndarray, joints: np.ndarray, limits: JointLimits):
        self.times = np.asarray(times, dtype=float)
        self._spline = CubicSpline(self.times, joints, axis=0, bc_type="clamped")
        self._lower, self._upper = limits.lower, limits.upper

    def __call__(self, t: float | np.ndarray) -> np.ndarray:
        at = np.clip(t, self.times[0], self.times[-1])
        return np.minimum(np.maximum(self._spline(at), self._lower), self._upper)


def played_samples(
    times: np.ndarray, joints: np.ndarray, limits: JointLimits, rate_hz: float
) -> tuple[np.ndarray, np.ndarray]:
    """(times, joints) commanded at `rate_hz` when `Played`, with the arm at rest one period
    before and after (so starting and stopping are judged too)."""
    times = np.asarray(times, dtype=float)
    period = 1.0 / rate_hz
    inner = np.arange(times[0], times[-1], period)
    stamps = np.concatenate([[times[0] - period], inner, [times[-1], times[-1] + period]])
    if len(inner) and times[-1] - inner[-1] < 1e-9:
        stamps = np.delete(stamps, -3)
    return stamps, Played(times, joints, limits)(stamps)


def playable_times(
    times: np.ndarray,
    joints: np.ndarray,
    limits: JointLimits,
    rate_hz: float,
    where_needed: bool = False,
) -> np.ndarray:
    """Sample times for a joint motion, `Played` at `rate_hz`, within velocity,
    acceleration and jerk: its first and last intervals lengthened where starting or stopping
    passes a limit, then the whole stretched uniformly where the rest does, or, with
    `where_needed`, only the intervals about the worst point, again and again (a motion
    that must be shown, one joint swinging fast for a moment: slowed there, the rest at its
    speed). Raises LimitError where that would take more than MAX_STRETCH of its duration
    (a joint that jumps)."""
    times = np.asarray(times, dtype=float) - float(times[0])
    joints = np.asarray(joints, dtype=float)
    if np.any(joints < limits.lower - LIMIT_TOLERANCE) or np.any(
        joints > limits.upper + LIMIT_TOLERANCE
    ):
        raise LimitError("the motion leaves the joints' position limits")
    duration, ease = float(times[-1]), 0.0
    while True:
        eased = times.copy()
        eased[1:] += ease
        eased[-1] += ease
        stamps, samples = played_samples(eased, joints, limits, rate_hz)
        ratios = motion_ratios(stamps, samples, limits)
        needs = {
            "velocity": ratios["velocity"][0],
            "acceleration": math.sqrt(ratios["acceleration"][0]),
            "jerk": math.cbrt(ratios["jerk"][0]),
        }
        worst = max(needs, key=needs.get)
        if needs[worst] <= 1.0:
            return eased
        if eased[-1] > MAX_STRETCH * duration:
            raise LimitError(
                f"joint {ratios[worst][2] + 1}'s {worst} stays {ratios[worst][0]:.3g} times "
                f"its limit played {MAX_STRETCH:g} times slower than made"
            )
        at = stamps[min(ratios[worst][1] + 1, len(stamps) - 1)]
        grow = min(needs[worst], 1.1) * 1.001
        if at <= eased[1] or at >= eased[-2]:
            ease += EASE_STEP_S
        elif where_needed:
            steps = np.diff(times)
            k = int(np.searchsorted(eased, at)) - 1
            for j, share in ((k - 1, 0.5), (k, 1.0), (k + 1, 0.5)):
                if 0 <= j < len(steps):
                    steps[j] *= 1.0 + (grow - 1.0) * share
            times = np.concatenate([[0.0], np.cumsum(steps)])
        else:
            times = times * grow


def _time_law(s: np.ndarray) -> np.ndarray:
    """The quintic from 0 to 1 at rest at both ends, with no acceleration there."""
    return s * s * s * (10.0 + s * (-15.0 + 6.0 * s))


def time_parameterise(
    path: np.ndarray, limits: JointLimits, rate_hz: float, at_least_s: float = 0.0
) -> tuple[np.ndarray, np.ndarray]:
    """(times, joints) sampled at `rate_hz` along a path of joint waypoints (linear between
    them), starting and ending at rest, as fast as the limits allow but no faster than
    `at_least_s`. Raises LimitError where no duration can make it (a waypoint outside the
    position limits)."""
    path = np.asarray(path, dtype=float)
    if np.any(path < limits.lower - LIMIT_TOLERANCE) or np.any(
        path > limits.upper + LIMIT_TOLERANCE
    ):
        raise LimitError("the path leaves the joints' position limits")
    length = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(path, axis=0), axis=1))])
    if length[-1] == 0.0:
        return np.array([0.0]), path[:1].copy()

    def sampled(duration: float) -> tuple[np.ndarray, np.ndarray]:
        count = max(2, int(np.ceil(duration * rate_hz)) + 1)
        times = np.linspace(0.0, duration, count)
        along = _time_law(times / duration) * length[-1]
        joints = np.stack([np.interp(along, length, path[:, k]) for k in range(path.shape[1])])
        return times, joints.T

    duration = max(at_least_s, 1.0 / rate_hz)
    for _ in range(60):
        times, joints = sampled(duration)
        ratios = motion_ratios(times, joints, limits)
        stretch = max(
            ratios["velocity"][0],
            np.sqrt(ratios["acceleration"][0]),
            np.cbrt(ratios["jerk"][0]),
        )
        if stretch <= 1.0:
            return times, joints
        duration *= max(stretch, 1.0 + 1e-3) * 1.001
    raise LimitError("no duration holds the path within the limits")
