"""The robot's limits under any input, and its deadman, measured on what it publishes.

A robot service of its own (a process, on free loopback ports) and this process acting as
its only client, as the assist service does: it opens a real-clock world and commands it.

Limits: for `seconds`, three kinds of input take turns every 0.25 s: extreme twists (each
component at the schema's bound, signs drawn anew each turn, so the robot scales them down),
bursts (25 twists at once, then 100 ms of silence: the deadman may catch the silence) and
direct joint targets drawn across the whole range. From every pair of consecutive states
(1/60 s of physics apart) come each joint's speed against its limit (the tighter of the
URDF's and Franka's datasheet's, sim/panda.py) and the grasp point's speed against the cap;
positions are checked against the limits too.

Deadman: `trials` times, the arm moves at full speed for 0.4 s; then the inputs stop. From
the last command sent (wall clock) to the first state saying `holding`, and to the first
state whose joints moved slower than STILL_RAD_S since the one before.
"""

from __future__ import annotations

import itertools
import threading
import time

import numpy as np
import zenoh

from bench.common import percentiles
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
from sim.world import MAX_HAND_SPEED

RATE_HZ = 100.0
TURN_S = 0.25
BURST = 25
STILL_RAD_S = 0.01
MOVE_S = 0.4
TOLERANCE = 1e-6  # rounding of the published joints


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


def _limits() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    from sim.world import open_world

    world = open_world(0, "easy", 3)
    try:
        return world.lower.copy(), world.upper.copy(), world.max_velocity.copy()
    finally:
        world.close()


def _windows(states: list[dict], max_velocity: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per pair of consecutive states: the largest joint speed / its limit, the hand speed."""
    times = np.array([s["time"] for s in states])
    joints = np.array([s["joints"] for s in states])
    hand = np.array([s["position"] for s in states])
    dt = np.diff(times)
    keep = dt > 0
    ratio = (np.abs(np.diff(joints, axis=0)) / dt[:, None] / max_velocity).max(axis=1)
    speed = np.linalg.norm(np.diff(hand, axis=0), axis=1) / dt
    return ratio[keep], speed[keep]


def measure_limits(arm: _Arm, seconds: float, rng: np.random.Generator, limits) -> dict:
    lower, upper, max_velocity = limits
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
    ratio, speed = _windows(states, max_velocity)
    joints = np.array([s["joints"] for s in states])
    outside = int(np.sum((joints < lower - TOLERANCE) | (joints > upper + TOLERANCE)))
    return {
        "windows": int(ratio.size),
        "velocity_violations": int(np.sum(ratio > 1.0 + TOLERANCE)),
        "max_velocity_ratio": float(ratio.max()) if ratio.size else 0.0,
        "max_hand_speed_mps": float(speed.max()) if speed.size else 0.0,
        "hand_speed_cap_mps": MAX_HAND_SPEED,
        "position_violations": outside,
    }


def measure_deadman(arm: _Arm, trials: int, rng: np.random.Generator, progress=None) -> dict:
    holding_ms, still_ms, coast_cm = [], [], []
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
        time.sleep(0.3)
        seen = [(t, s) for t, s in arm.take() if t > last]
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
                figures["deadman"] = measure_deadman(arm, trials, rng, progress)
            finally:
                arm.close()
    return figures
