"""assist bench load: how many sessions at once the services hold on this machine.

For K = 4, 8, 12, ...: K real-clock sessions, each its own physics client in the robot
service and a simulated user (sim/users.py) in this process acting at 100 Hz on the
latest state it saw. After a settling second, each K runs for a measured window; the
robot reports every command's latency from the input's stamp to acceptance. A K is held
when the p99 of those latencies is <= 5 ms and no command is lost (every input sent became
a command the robot received). `sessions_held` is the largest K held before two Ks in a
row fail.
"""

from __future__ import annotations

import time
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import zenoh

from bench.common import percentiles, robot_stats
from protocols.messages import STATE
from services.client import SessionClient, wait_for_services
from services.up import ASSISTANCE, Supervisor
from services.wire import scene_from_message
from sim.users import STRATEGIES, SimulatedUser, sample_user

P99_LIMIT_MS = 5.0
RATE_HZ = 100.0


class _User:
    """One simulated user's session, acting on the latest state."""

    def __init__(self, zsession: zenoh.Session, index: int, seed: int):
        self.rng = np.random.default_rng([seed, index])
        self.state: dict | None = None
        self.client = SessionClient.start(
            zsession,
            f"load-{index}",
            seed=seed * 100 + index % 8,
            arbitration="timid",
            clock="real",
        )
        # the newest state is all a user acts on: a one-slot ring, no callback per state
        self.states = zsession.declare_subscriber(
            self.client.keys["state"], zenoh.handlers.RingChannel(1)
        )
        self.scene = scene_from_message(self.client.started["scene"])
        self.params = sample_user(STRATEGIES[index % len(STRATEGIES)], self.rng)
        self.sent = 0
        self.restarting = False
        self._new_user()

    def _new_user(self) -> None:
        goal = int(self.rng.integers(len(self.scene.objects)))
        self.user = SimulatedUser(self.params, self.scene, goal, self.rng, 1.0 / RATE_HZ)
        self.started = time.monotonic()

    def tick(self, pool: ThreadPoolExecutor) -> None:
        if self.restarting:
            return
        sample = self.states.try_recv()
        if sample is not None:
            self.state = STATE.parse(sample.payload.to_bytes())
        state = self.state or self.client.started["state"]
        act = self.user.act(
            time.monotonic() - self.started,
            np.array(state["position"]),
            np.array(state["orientation"]),
            np.array(state["linear_velocity"]),
        )
        if act.close:  # reached: a new episode, so the load stays on
            self.restarting = True
            pool.submit(self._restart)
            return
        self.client.send(act.linear.tolist(), act.angular.tolist(), sent_ns=time.time_ns())
        self.sent += 1

    def _restart(self) -> None:
        self.client.next_episode()
        self._new_user()
        self.restarting = False


def _drive(users: list[_User], seconds: float, pool: ThreadPoolExecutor) -> float:
    """Tick every user at 100 Hz for `seconds`, their phases spread over the period (people
    do not act in step); returns the fraction of late ticks."""
    start, late = time.monotonic(), 0
    ticks = round(seconds * RATE_HZ)
    for i in range(ticks):
        for j, user in enumerate(users):
            delay = start + (i + j / len(users)) / RATE_HZ - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            elif delay < -1.0 / RATE_HZ:
                late += 1
            user.tick(pool)
    return late / max(1, ticks * len(users))


def measure(zsession: zenoh.Session, k: int, seconds: float, seed: int) -> dict:
    with ThreadPoolExecutor(4) as pool:
        users = list(pool.map(lambda i: _User(zsession, i, seed), range(k)))
        try:
            _drive(users, 1.0, pool)  # settle: first states, first commands
            before = {
                u.client.session: robot_stats(zsession, u.client.user, u.client.session)
                for u in users
            }
            sent_before = {u.client.session: u.sent for u in users}
            late = _drive(users, seconds, pool)
            time.sleep(0.2)
            accepted, lost, sent = [], 0, 0
            for u in users:
                stats = robot_stats(zsession, u.client.user, u.client.session)
                old = before[u.client.session]
                accepted += stats["accepted_ms"][len(old["accepted_ms"]) :]
                # a command made just before a new episode began arrives stale: not lost
                got = stats["commands"] + stats["stale"] - old["commands"] - old["stale"]
                n = u.sent - sent_before[u.client.session]
                lost += max(0, n - got)
                sent += n
        finally:
            for u in users:
                try:
                    u.states.undeclare()
                    u.client.end()
                finally:
                    u.client.close()
    p50, p99 = percentiles(accepted, 50, 99)
    return {
        "sessions": k,
        "p50_ms": p50,
        "p99_ms": p99,
        "inputs": sent,
        "lost": lost,
        "client_late": late,
        "held": bool(p99 <= P99_LIMIT_MS and lost == 0),
    }


def run(
    seconds: float = 5.0,
    step: int = 4,
    max_sessions: int = 40,
    seed: int = 0,
    verbose: bool = False,
    on_point=None,
) -> dict:
    curve, held, failures = [], 0, 0
    with Supervisor.on_free_ports(ASSISTANCE, verbose=verbose) as services:
        services.wait_ready()
        from services.zconfig import zenoh_config

        with zenoh.open(zenoh_config(connect=services.client_endpoints())) as zsession:
            wait_for_services(zsession)
            for k in range(step, max_sessions + 1, step):
                point = measure(zsession, k, seconds, seed)
                curve.append(point)
                if on_point is not None:
                    on_point(point)
                if point["held"]:
                    held, failures = k, 0
                else:
                    failures += 1
                    if failures == 2:
                        break
    return {
        "sessions_held": held,
        "p99_limit_ms": P99_LIMIT_MS,
        "seconds_per_point": seconds,
        "curve": curve,
    }
