"""assist bench latency: from a client's input to the command accepted in the robot process.

A client process (this one) starts a real-clock session and puts user input at 100 Hz, each
stamped with its send time. The assist service turns it into a command; the robot records,
per command, when it was accepted (validated, clamped, set as the target of its next physics
step) and when that step ran. Same host, so the stamps share one clock. Run with peers on
loopback, then with every process a client of a Zenoh router. The baseline is a bare zenoh
round trip between two processes, measured in the same run at the same rate.

Then, with peers, the robot's P side by side: two sessions in a wall scene under aggressive
assistance, one with the straight-line P and one with the optimised P, the user steering
for each object's pregrasp in turn (3 s each), so that assistance is engaged and the
planner thread replans and plans anew for each new goal while the inputs come in (the
user keeps above the wall until over the object, so the arm is not pressed against it).
"""

from __future__ import annotations

import argparse
import math
import subprocess
import sys
import threading
import time

import numpy as np
import zenoh

from bench.common import percentiles, robot_stats
from cli.args import integer
from clients.session import SessionClient, wait_for_services
from learners.base.goals import PREGRASP_DISTANCE
from protocols import keys
from protocols.messages import STATE, STATS, SessionOptions
from protocols.pacing import CycleTimer
from protocols.teleop import UserInput
from services.bus import query, zenoh_config
from services.ports import reserve_ports
from services.registry import SESSION_SERVICES
from services.supervisor import Supervisor, die_with_parent, local_router
from sim.study import COMPARED_POLICIES

RATE_HZ = 100.0
WARMUP = 100
STEER_SPEED = 0.1  # m/s toward the object steered for
STEER_S = 3.0  # seconds per object
OVER_Z = 0.45  # m: the steering user keeps above the wall until over the object


def _paced(count: int, rate: float):
    timer = CycleTimer(1.0 / rate, max_lag_s=None)  # every input counts: none skipped
    for i in range(count):
        timer.wait()
        yield i


def measure_session(
    config: zenoh.Config, inputs: int, user: str, policy: str | None = None
) -> dict:
    """Small circles in an easy scene under timid assistance; or (`policy` given) steer
    for each object in turn in a wall scene under aggressive assistance with that P."""
    steer = policy is not None
    with zenoh.open(config) as zsession:
        wait_for_services(zsession, timeout=30.0)
        hand = {}
        options = SessionOptions(
            seed=1 if steer else 0,
            difficulty="wall" if steer else "easy",
            arbitration="aggressive" if steer else "timid",
            clock="real",
            policy=policy or "straight",
        )
        client = SessionClient.start(
            zsession,
            user,
            options,
            subscriptions={"state": lambda b: hand.update(STATE.parse(b))} if steer else None,
        )
        targets = [  # each object's first pregrasp
            np.array(g["position"]) - PREGRASP_DISTANCE * np.array(g["approach"])
            for g in (o["grasps"][0] for o in client.started["scene"]["objects"])
        ]
        try:
            plans = _assist_counter(zsession, "plans")
            failures = _assist_counter(zsession, "plan_failures")
            for i in _paced(WARMUP + inputs, RATE_HZ):
                if steer:
                    position = np.array(hand.get("position", client.started["state"]["position"]))
                    linear = _steer(targets, i, position)
                else:
                    phase = 2 * math.pi * i / (4 * RATE_HZ)  # small circles: the arm keeps moving
                    linear = np.array([0.03 * math.cos(phase), 0.03 * math.sin(phase), 0.0])
                client.send(UserInput(linear, np.zeros(3)), sent_ns=time.time_ns())
            time.sleep(0.2)
            stats = robot_stats(zsession, client.user, client.session)
            client.end()
            plans = _assist_counter(zsession, "plans") - plans
            failures = _assist_counter(zsession, "plan_failures") - failures
        finally:
            client.close()
    accepted = stats["accepted_ms"][WARMUP:]
    applied = stats["applied_ms"][WARMUP:]
    p50, p99 = percentiles(accepted, 50, 99)
    (applied_p50,) = percentiles(applied, 50)
    return {
        "p50_ms": p50,
        "p99_ms": p99,
        "applied_p50_ms": applied_p50,
        "inputs": inputs,
        "lost": WARMUP + inputs - stats["commands"],
        **({"plans": plans, "plan_failures": failures} if steer else {}),
    }


def _steer(targets: list[np.ndarray], i: int, position: np.ndarray) -> np.ndarray:
    """Input `i` of the steering user: toward the object of the moment, above the wall
    until over it."""
    target = targets[int(i / RATE_HZ / STEER_S) % len(targets)].copy()
    if np.linalg.norm(target[:2] - position[:2]) > 0.05:
        target[2] = max(target[2], OVER_Z)
    offset = target - position
    distance = float(np.linalg.norm(offset))
    return offset * min(STEER_SPEED, 2.0 * distance) / max(distance, 1e-9)


def _assist_counter(zsession: zenoh.Session, name: str) -> int:
    return query(zsession, keys.stats_key("assist"), b"", STATS)["counters"].get(name, 0)


def echo(endpoint: str) -> None:
    """The far end of the bare round trip: pong every ping, until stdin closes."""
    config = zenoh_config(listen=[endpoint])
    with zenoh.open(config) as zsession:
        publisher = zsession.declare_publisher(keys.bench_key("pong"), express=True)
        subscriber = zsession.declare_subscriber(
            keys.bench_key("ping"), lambda sample: publisher.put(sample.payload.to_bytes())
        )
        print("ready", flush=True)
        sys.stdin.read()
        subscriber.undeclare()


def zenoh_rtt(samples: int) -> float:
    with reserve_ports(1) as lease:
        return _rtt_at(lease.endpoints()[0], samples)


def _rtt_at(endpoint: str, samples: int) -> float:
    proc = subprocess.Popen(
        [sys.executable, "-m", "bench.latency", "--echo", endpoint],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        preexec_fn=die_with_parent,
    )
    try:
        proc.stdout.readline()
        with zenoh.open(zenoh_config(connect=[endpoint])) as zsession:
            arrived = threading.Event()
            subscriber = zsession.declare_subscriber(
                keys.bench_key("pong"), lambda s: arrived.set()
            )
            publisher = zsession.declare_publisher(keys.bench_key("ping"), express=True)
            rtts = []
            for _ in _paced(WARMUP + samples, RATE_HZ):
                arrived.clear()
                sent = time.perf_counter()
                publisher.put(b"ping")
                if arrived.wait(1.0):
                    rtts.append((time.perf_counter() - sent) * 1e3)
            subscriber.undeclare()
    finally:
        proc.stdin.close()
        proc.wait(timeout=5)
    return percentiles(rtts[WARMUP:], 50)[0]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--inputs", type=integer(100), default=3000, help="inputs per mode (3000)")


def main(options: argparse.Namespace) -> dict:
    return run(inputs=options.inputs, verbose=options.verbose)


def run(inputs: int = 3000, verbose: bool = False) -> dict:
    figures: dict = {}
    figures["zenoh_rtt_p50_ms"] = zenoh_rtt(500)
    with Supervisor.on_free_ports(SESSION_SERVICES, verbose=verbose) as services:
        services.wait_ready()
        peers = zenoh_config(connect=services.client_endpoints())
        peer = measure_session(peers, inputs, "bench")
        for policy in COMPARED_POLICIES:
            result = measure_session(peers, inputs, f"bench-{policy}", policy)
            for key, value in result.items():
                figures[f"wall_{policy}.{key}"] = value
    with (
        local_router() as router,
        Supervisor(
            endpoints={}, mode="client", connect=[router], services=SESSION_SERVICES
        ) as services,
    ):
        services.wait_ready()
        routed = measure_session(zenoh_config(connect=[router], mode="client"), inputs, "bench")
    for name, result in (("peer", peer), ("router", routed)):
        for key, value in result.items():
            figures[f"{name}.{key}"] = value
    figures["applied_p50_ms"] = peer["applied_p50_ms"]
    figures["peer_p50/zenoh_rtt_p50"] = peer["p50_ms"] / figures["zenoh_rtt_p50_ms"]
    for q in ("p50", "p99"):
        figures[f"optimised_{q}/straight_{q}"] = (
            figures[f"wall_optimised.{q}_ms"] / figures[f"wall_straight.{q}_ms"]
        )
    return figures


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description="the echo end of the bare zenoh round trip")
    parser.add_argument("--echo", required=True, metavar="ENDPOINT")
    echo(parser.parse_args().echo)
