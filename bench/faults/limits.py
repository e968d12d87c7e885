"""The robot's limits under any input, and its deadman, measured on what it publishes.

A robot service of its own (a process, on free loopback ports) and this process acting as
its only client, as the assist service does: it opens a real-clock world and commands it.

Limits: for `seconds`, three kinds of input take turns every 0.25 s: extreme twists (each
component at the schema's bound, signs drawn anew each turn, so the robot scales them down),
bursts (25 twists at once, then 100 ms of silence: the deadman may catch the silence) and
direct joint targets drawn across the whole range (which ask the arm into the table and
the objects too). From every window of consecutive states (1/60 s of physics apart: two for
a velocity, three for an acceleration, four for a jerk) come each joint's velocity,
acceleration and jerk against its limit (the tighter of the URDF's and Franka's
datasheet's, sim/panda.py), counted as violations past 1 (learners/motion/limits.py
`window_figures`), and the grasp point's speed against the cap and its translational and
rotational acceleration against the datasheet's; positions are checked against the limits.

Deadman: `trials` times, the arm moves at full speed for 0.4 s; then the inputs stop. From
the last command sent (wall clock) to the first state saying `holding`, and to the first
state whose joints moved slower than STILL_RAD_S since the one before. The arm cannot stop
faster than its deceleration limits let it: `braking_ms` is that least time from the
state at the last command (the slowest joint's speed over its limit, at the share the rate
limiter plans to), and `still_after_braking_ms` what the deadman took beyond it.
"""

from __future__ import annotations

import itertools
import threading
import time

import numpy as np
import zenoh

from bench.common import percentiles
from learners.base.geometry import rotation_error
from learners.motion.limits import SHARE, JointLimits, window_figures
from protocols import keys
from protocols.messages import (
    COMMAND,
    MAX_ANGULAR,
    MAX_LINEAR,
    ROBOT_OPEN,
    ROBOT_OPENED,
    STATE,
    STATS,
)
from services.bus import query, zenoh_config
from services.supervisor import Supervisor
from sim.panda import DATASHEET_HAND_ACCELERATION
from sim.world import MAX_HAND_SPEED

RATE_HZ = 100.0
TURN_S = 0.25
BURST = 25
STILL_RAD_S = 0.01
MOVE_S = 0.4


class _Arm:
    """One world of the robot service, commanded as the assist service would."""

    def __init__(self, zsession: zenoh.Session, user: str, session: str):
        self.zenoh = zsession
        self.states: list[tuple[float, dict]] = []  # (wall time received, state)
        self.lock = threading.Lock()
        self._sub = zsession.declare_subscriber(
            keys.session_key(user, session, "state"), self._on_state
        )
        self._pub = zsession.declare_publisher(
            keys.session_key(user, session, "command"),
            express=True,
            congestion_control=zenoh.CongestionControl.BLOCK,
        )
        opened = query(
            zsession,
            keys.robot_key(user, session, "open"),
            ROBOT_OPEN.dump(seed=0, difficulty="easy", clock="real", min_goals=3),
            ROBOT_OPENED,
            timeout=30.0,
        )
        self.state = opened["state"]
        self.tick = 0
        self.user, self.session = user, session

    def _on_state(self, sample: zenoh.Sample) -> None:
        state = STATE.parse(sample.payload.to_bytes())
        with self.lock:
            self.states.append((time.monotonic(), state))

    def command(self, twist=None, joints=None) -> float:
        body = {"episode": 0, "tick": self.tick}
        if joints is not None:
            body["joints"] = list(map(float, joints))
        else:
            body["twist"] = list(map(float, twist))
        self._pub.put(COMMAND.dump(**body))
        self.tick += 1
        return time.monotonic()

    def take(self) -> list[tuple[float, dict]]:
        with self.lock:
            out, self.states = self.states, []
        return out

    def close(self) -> None:
        self._sub.undeclare()
        self._pub.undeclare()
        query(self.zenoh, keys.robot_key(self.user, self.session, "close"), b"", STATS)


def _limits() -> JointLimits:
    from sim.world import open_world

    world = open_world(0, "easy", 3)
    try:
        return world.limits
    finally:
        world.close()


def hand_figures(states: list[dict]) -> dict:
    """The grasp point's largest speed, and its translational and rotational accelerations'
    largest ratios to the datasheet's, over windows of consecutive states."""
    times = np.array([s["time"] for s in states])
    hand = np.array([s["position"] for s in states])
    quats = np.array([s["orientation"] for s in states])
    dt = np.diff(times)
    linear = np.diff(hand, axis=0) / dt[:, None]
    angular = np.array([rotation_error(a, b) for a, b in itertools.pairwise(quats)])
    angular = angular.reshape(-1, 3) / dt[:, None]
    middle = 0.5 * (times[1:] + times[:-1])
    out = {"max_hand_speed_mps": float(np.linalg.norm(linear, axis=1).max(initial=0.0))}
    for key, velocity, limit in (
        ("max_hand_acceleration_ratio", linear, DATASHEET_HAND_ACCELERATION[0]),
        ("max_hand_rotational_acceleration_ratio", angular, DATASHEET_HAND_ACCELERATION[1]),
    ):
        change = np.diff(velocity, axis=0) / np.diff(middle)[:, None]
        out[key] = float(np.linalg.norm(change, axis=1).max(initial=0.0)) / limit
    return out


def measure_limits(arm: _Arm, seconds: float, rng: np.random.Generator, limits) -> dict:
    lower, upper = limits.lower, limits.upper
    bound = np.array([MAX_LINEAR] * 3 + [MAX_ANGULAR] * 3)
    arm.take()
    period = 1.0 / RATE_HZ
    start = time.monotonic()
    turn = -1
    while (now := time.monotonic()) - start < seconds:
        this_turn = int((now - start) / TURN_S)
        if this_turn != turn:
            turn = this_turn
            kind = ("twist", "burst", "joints")[turn % 3]
            signs = rng.choice([-1.0, 1.0], size=6)
            target = rng.uniform(lower + 0.05, upper - 0.05)
        if kind == "twist":
            arm.command(twist=signs * bound)
            time.sleep(period)
        elif kind == "burst":
            for _ in range(BURST):
                arm.command(twist=signs * bound)
            time.sleep(0.1)
        else:
            arm.command(joints=target)
            time.sleep(period)
    time.sleep(0.1)
    states = [s for _, s in arm.take()]
    states = states[:1] + [b for a, b in itertools.pairwise(states) if b["time"] > a["time"]]
    times = np.array([s["time"] for s in states])
    joints = np.array([s["joints"] for s in states])
    figures = window_figures(times, joints, limits)
    hand = hand_figures(states)
    return {
        "windows": max(0, figures.pop("samples") - 1),
        **figures,
        "max_hand_speed_mps": hand["max_hand_speed_mps"],
        "hand_speed_cap_mps": MAX_HAND_SPEED,
        "max_hand_acceleration_ratio": hand["max_hand_acceleration_ratio"],
        "max_hand_rotational_acceleration_ratio": hand["max_hand_rotational_acceleration_ratio"],
    }


def braking_ms(state: dict, previous: dict, limits: JointLimits) -> float:
    """The least time the arm needs to stop from the joint velocities between two states,
    at the rate limiter's share of the deceleration limits."""
    speed = np.abs(np.subtract(state["joints"], previous["joints"])) / (
        state["time"] - previous["time"]
    )
    return float(np.max(speed / (limits.acceleration * SHARE))) * 1e3


def measure_deadman(
    arm: _Arm, trials: int, rng: np.random.Generator, limits: JointLimits, progress=None
) -> dict:
    holding_ms, still_ms, coast_cm, least_ms, beyond_ms = [], [], [], [], []
    for trial in range(trials):
        direction = rng.normal(size=3)
        direction /= np.linalg.norm(direction)
        direction[2] = abs(direction[2]) * 0.3  # mostly sideways: the arm keeps its room
        arm.take()
        last = time.monotonic()
        end = last + MOVE_S
        while (now := time.monotonic()) < end:
            last = arm.command(twist=[*(direction * MAX_LINEAR), 0.0, 0.0, 0.0])
            time.sleep(max(0.0, 1.0 / RATE_HZ - (time.monotonic() - now)))
        time.sleep(0.5)
        received = arm.take()
        moving = [s for t, s in received if t <= last][-2:]
        least = None
        if len(moving) == 2 and moving[1]["time"] > moving[0]["time"]:
            least = braking_ms(moving[1], moving[0], limits)
            least_ms.append(least)
        seen = [(t, s) for t, s in received if t > last]
        before = [s for t, s in seen]
        held = next((t for t, s in seen if s["holding"]), None)
        still, at = None, None
        for (_, s0), (t1, s1) in itertools.pairwise(seen):
            dt = s1["time"] - s0["time"]
            if (
                dt > 0
                and np.max(np.abs(np.subtract(s1["joints"], s0["joints"]))) / dt < STILL_RAD_S
            ):
                still, at = t1, s1
                break
        if held is not None:
            holding_ms.append((held - last) * 1e3)
        if still is not None:
            still_ms.append((still - last) * 1e3)
            if least is not None:
                beyond_ms.append(still_ms[-1] - least)
            coast_cm.append(
                float(np.linalg.norm(np.subtract(at["position"], before[0]["position"]))) * 100
            )
        else:
            still_ms.append(float("inf"))
        # back toward the middle for the next trial
        for _ in range(int(0.4 * RATE_HZ)):
            arm.command(twist=[*(-direction * MAX_LINEAR), 0.0, 0.0, 0.0])
            time.sleep(1.0 / RATE_HZ)
        time.sleep(0.2)
        if progress:
            progress(trial + 1, trials)
    (held_p50, held_p99), (still_p50, still_p99) = (
        percentiles(holding_ms, 50, 99),
        percentiles(still_ms, 50, 99),
    )

    return {
        "trials": trials,
        "holding_ms_p50": held_p50,
        "holding_ms_p99": held_p99,
        "still_ms_p50": still_p50,
        "still_ms_p99": still_p99,
        "still_ms_max": float(max(still_ms)) if still_ms else float("nan"),
        "braking_ms_p50": percentiles(least_ms, 50)[0],
        "still_after_braking_ms_p99": percentiles(beyond_ms, 99)[0],
        "coast_cm_max": float(max(coast_cm)) if coast_cm else float("nan"),
    }


def limits_and_deadman(seconds: float, trials: int, seed: int, progress=None) -> dict:
    """{"limits": {...}, "deadman": {...}} from a robot service of its own."""
    rng = np.random.default_rng(seed)
    limits = _limits()
    with Supervisor.on_free_ports(("robot",)) as robot:
        robot.wait_ready()
        config = zenoh_config(connect=robot.client_endpoints())
        with zenoh.open(config) as zsession:
            arm = _Arm(zsession, "faults", f"limits{seed}")
            try:
                figures = {"limits": measure_limits(arm, seconds, rng, limits)}
                figures["deadman"] = measure_deadman(arm, trials, rng, limits, progress)
            finally:
                arm.close()
    return figures
