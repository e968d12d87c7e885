"""Benchmark one assistance tick (learners/assist/assistance.py Assistant.step: predict with eq. 2,
incremental + arbitrate + P + blend), the tick the services and the in-process study run.

10 objects x 4 grasps, a hand sweeping over them with noisy input, aggressive assistance.
Reports the tick's p50 and p99 over 10,000 ticks, and `length_ratio`: the median tick time
of an assistant with 10,000 ticks behind it over that of one reset every 10 ticks, run
alternately on the same inputs; it stays near 1 when a tick is O(goals), not O(trajectory
length). (Both arms of that side-by-side assist at every tick: aggressive assistance skips
P while the belief is unsure, and a freshly reset belief always is.) As a side-by-side
baseline it also times the brute-force batch posterior over the same 10,000-tick trajectory,
and a learned user's tick (cost-to-go along routes past a wall) against the straight-line one.
`hindsight` is the tick in its other mode (learners/assist/hindsight.py: the action for the
whole belief, no P), on the same sweep, alternating tick for tick with the aggressive one
(`hindsight.over_aggressive_p50`).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from cli.args import integer
from learners.assist.arbitration import arbitration_from_spec
from learners.assist.assistance import Assistant, StraightLineP
from learners.base.geometry import hand_orientation
from learners.base.goals import Goal, GoalSet, Grasp
from learners.base.scene import Box
from learners.intent.prediction import GoalPredictor, batch_log_posterior

PERIOD_S = 4.0
ALWAYS = "ramp:0.0:0.01:0.9"  # assists at every tick (the top goal always holds >= 1/10)
CENTER = np.array([0.55, 0.0, 0.2])


def synthetic_goals(rng: np.random.Generator, objects: int = 10, grasps: int = 4) -> GoalSet:
    goals = []
    for i in range(objects):
        center = np.array([rng.uniform(0.4, 0.7), rng.uniform(-0.3, 0.3), 0.05])
        options = []
        for k in range(grasps):
            yaw = k * np.pi / grasps
            down = np.array([0.0, 0.0, -1.0])
            closing = np.array([np.cos(yaw), np.sin(yaw), 0.0])
            options.append(Grasp(center.copy(), hand_orientation(down, closing), down))
        goals.append(Goal(f"object{i}", tuple(options)))
    return GoalSet(goals)


def _sweep(k: int, dt: float, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """A hand sweeping over the goals on a 4 s loop, with noisy user input."""
    phase = 2 * np.pi * k * dt / PERIOD_S
    position = CENTER + np.array([0.15 * np.sin(phase), 0.25 * np.sin(2 * phase), 0.0])
    velocity = np.array([0.15 * np.cos(phase), 0.5 * np.cos(2 * phase), 0.0])
    user = np.zeros(6)
    user[:3] = velocity * (2 * np.pi / PERIOD_S) + 0.02 * rng.standard_normal(3)
    return position, user


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--ticks", type=integer(100), default=10_000, help="ticks timed (10000)")
    parser.add_argument(
        "--seed", type=integer(0), default=0, help="seed of the goals and input (0)"
    )


def main(options: argparse.Namespace) -> dict:
    return run(ticks=options.ticks, seed=options.seed)


def run(ticks: int = 10_000, side_by_side: int = 2_000, seed: int = 0) -> dict:
    rng = np.random.default_rng(seed)
    goals = synthetic_goals(rng)
    orientation = hand_orientation(np.array([0.0, 0.0, -1.0]), np.array([0.0, -1.0, 0.0]))
    dt = 0.01

    def assistant(predictor: GoalPredictor, arbitration: str = "aggressive") -> Assistant:
        return Assistant(predictor, arbitration_from_spec(arbitration), StraightLineP(goals))

    def tick(assist: Assistant, position: np.ndarray, user: np.ndarray) -> int:
        start = time.perf_counter_ns()
        assist.step(position, orientation, user, dt)
        return time.perf_counter_ns() - start

    long_run = assistant(GoalPredictor(goals))
    durations = np.empty(ticks)
    positions = np.empty((ticks + 1, 3))
    for k in range(ticks):
        positions[k], user = _sweep(k, dt, rng)
        durations[k] = tick(long_run, positions[k], user)
    positions[ticks] = positions[ticks - 1]
    # Side by side on the same inputs, alternating so machine noise hits both alike: the
    # predictor with 10,000 ticks behind it, and one restarted every 10 ticks.
    long_run.arbitration = arbitration_from_spec(ALWAYS)
    short_run = assistant(GoalPredictor(goals), ALWAYS)
    late, early = np.empty(side_by_side), np.empty(side_by_side)
    for k in range(side_by_side):
        position, user = _sweep(ticks + k, dt, rng)
        if k % 10 == 0:
            short_run.reset()
        late[k] = tick(long_run, position, user)
        early[k] = tick(short_run, position, user)
    # A learned user's tick: cost-to-go along the cheapest clear route past a wall, under
    # weights that use every feature; side by side with the straight-line tick.
    wall = Box("wall", np.array([0.36, 0.0, 0.17]), np.array([0.02, 0.12, 0.17]))
    learned = np.array([0.6, 0.1, 0.2, 0.4, 0.5, 0.05, 0.3])
    routes = assistant(GoalPredictor(goals, learned, obstacles=(wall,)))
    straight = assistant(GoalPredictor(goals, learned))
    route_ticks, line_ticks = np.empty(side_by_side), np.empty(side_by_side)
    for k in range(side_by_side):
        position, user = _sweep(k, dt, rng)
        route_ticks[k] = tick(routes, position, user)
        line_ticks[k] = tick(straight, position, user)
    # hindsight beside aggressive blending, alternating on the same inputs
    hindsight, blended = (
        assistant(GoalPredictor(goals), "hindsight"),
        assistant(GoalPredictor(goals)),
    )
    hindsight_ticks, blended_ticks = np.empty(ticks), np.empty(ticks)
    for k in range(ticks):
        position, user = _sweep(k, dt, rng)
        hindsight_ticks[k] = tick(hindsight, position, user)
        blended_ticks[k] = tick(blended, position, user)
    quats = np.repeat(orientation[None, :], ticks + 1, axis=0)
    batch_start = time.perf_counter_ns()
    batch_log_posterior(goals, positions, quats)
    batch_ns = time.perf_counter_ns() - batch_start
    timed = durations[10:]
    return {
        "ticks": ticks,
        "objects": len(goals),
        "grasps": len(goals.positions),
        "p50_us": float(np.percentile(timed, 50) / 1e3),
        "p99_us": float(np.percentile(timed, 99) / 1e3),
        "length_ratio": float(np.median(late) / np.median(early)),
        "batch_us_at_10000": float(batch_ns / 1e3),
        "batch_over_tick_p50": float(batch_ns / np.percentile(timed, 50)),
        "route_p50_us": float(np.median(route_ticks) / 1e3),
        "route_over_straight_p50": float(np.median(route_ticks) / np.median(line_ticks)),
        "hindsight": {
            "p50_us": float(np.percentile(hindsight_ticks[10:], 50) / 1e3),
            "p99_us": float(np.percentile(hindsight_ticks[10:], 99) / 1e3),
            "over_aggressive_p50": float(
                np.median(hindsight_ticks[10:]) / np.median(blended_ticks[10:])
            ),
        },
    }
