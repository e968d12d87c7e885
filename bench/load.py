"""assist bench load: how many sessions at once the services hold on this machine.

For K = 4, 8, 12, ...: K real-clock sessions, each its own physics client in the robot
service and a simulated user (sim/users.py) in this process acting at 100 Hz on the
latest state it saw. After a settling second, each K runs for a measured window; the
robot reports every command's latency from the input's stamp to acceptance. A K is held
when the p99 of those latencies is <= 5 ms and no command is lost (every input sent became
a command the robot received). `sessions_held` is the largest K held before two Ks in a
row fail.

Beside it, where the CPU goes: each service process's CPU time over the window at K=8
divided by the inputs sent (`cpu_ms_per_input.<process>`, /proc), and the same kind of
session run in one process with no messages (`cpu_ms_per_input_in_process`: the world's
physics and the assistance tick a tick, the simulated user's acting left out), with their
ratio (`cpu_ratio_to_in_process`). `--profile DIR` says which functions took it.

`--instances N` (N > 1): the sweep again with N assist services sharing the users
(services/owners.py), beside the one with one; then, with HANDOVER_SESSIONS sessions
running, the instance owning the most is killed, and `handover_s` is the time until the
robot accepts a command again for each of its sessions (taken over by another instance),
with peers and then through a router (`router.*`).
"""

from __future__ import annotations

import argparse
import contextlib
import os
import signal
import sys
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import zenoh

from bench.common import every_instance_stats, percentiles, robot_stats
from bench.cpu import cpu_seconds
from cli.args import integer, number
from clients.session import SessionClient, wait_for_services
from learners.base.scene import Scene
from protocols.messages import STATE, SessionOptions
from protocols.pacing import CycleTimer
from protocols.schema import ProtocolError
from protocols.teleop import Observation
from services.bus import zenoh_config
from services.registry import SESSION_SERVICES
from services.supervisor import Supervisor, local_router
from sim.users import STRATEGIES, SimulatedUser, sample_user

P99_LIMIT_MS = 5.0
RATE_HZ = 100.0
RESTART_TRIES = 25  # a user's next episode, asked again every 0.2 s while it is refused
HANDOVER_SESSIONS = 8  # sessions running while an instance is killed
HANDOVER_WAIT_S = 10.0  # the longest a handover is waited for


class _User:
    """One simulated user's session, acting on the latest state."""

    def __init__(self, zsession: zenoh.Session, index: int, seed: int):
        self.rng = np.random.default_rng([seed, index])
        self.state: dict | None = None
        self.client = SessionClient.start(
            zsession,
            f"load-{index}",
            SessionOptions(seed=seed * 100 + index % 8, arbitration="timid", clock="real"),
        )
        # the newest state is all a user acts on: a one-slot ring, no callback per state
        self.states = zsession.declare_subscriber(
            self.client.keys["state"], zenoh.handlers.RingChannel(1)
        )
        self.scene = Scene.from_dict(self.client.started["scene"])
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
        state = dict(self.state or self.client.started["state"])
        state["time"] = time.monotonic() - self.started
        act = self.user.act(Observation.of_state(state))
        if act.close:  # reached: a new episode, so the load stays on
            self.restarting = True
            pool.submit(self._restart)
            return
        self.client.send(act, sent_ns=time.time_ns())
        self.sent += 1

    def _restart(self) -> None:
        for _ in range(RESTART_TRIES):  # an owner may be handing the session over
            try:
                self.client.next_episode()
                break
            except ProtocolError:
                time.sleep(0.2)
        self._new_user()
        self.restarting = False


def _drive(users: list[_User], seconds: float, pool: ThreadPoolExecutor) -> float:
    """Tick every user at 100 Hz for `seconds`, their phases spread over the period (people
    do not act in step); returns the fraction of late ticks."""
    timer = CycleTimer(1.0 / (RATE_HZ * len(users)), max_lag_s=None)  # one slot a user-tick
    late = 0
    ticks = round(seconds * RATE_HZ)
    for _ in range(ticks):
        for user in users:
            late += timer.remaining() < -1.0 / RATE_HZ
            timer.wait()
            user.tick(pool)
    return late / max(1, ticks * len(users))


def measure(
    zsession: zenoh.Session, k: int, seconds: float, seed: int, pids: dict[str, int] | None = None
) -> dict:
    """K sessions for `seconds`; with `pids` (service -> pid), each service's CPU per input
    over the window, ms."""
    pids = pids or {}
    with ThreadPoolExecutor(4) as pool:
        users = list(pool.map(lambda i: _User(zsession, i, seed), range(k)))
        try:
            _drive(users, 1.0, pool)  # settle: first states, first commands
            before = {
                u.client.session: robot_stats(zsession, u.client.user, u.client.session)
                for u in users
            }
            sent_before = {u.client.session: u.sent for u in users}
            cpu_before = {name: cpu_seconds(pid) for name, pid in pids.items()}
            late = _drive(users, seconds, pool)
            cpu = {name: cpu_seconds(pid) - cpu_before[name] for name, pid in pids.items()}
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
        "cpu_ms_per_input": {name: t * 1e3 / max(1, sent) for name, t in cpu.items()},
    }


def in_process_ms(seed: int, ticks: int = 1500) -> float:
    """CPU ms per tick of the same kind of session in one process, no messages: the world's
    physics for the control period and the assistance tick (sim/episode.py run_episode,
    as `assist demo --in-process` runs it). The simulated user's own acting is left out:
    in the services' figures it is this bench's, not theirs."""
    from learners.assist.arbitration import arbitration_from_spec
    from learners.assist.assistance import Assistant
    from learners.intent.prediction import GoalPredictor
    from sim.episode import run_episode
    from sim.policies import p_policy
    from sim.world import open_world

    options = SessionOptions(seed=seed * 100, arbitration="timid", clock="real")
    world = open_world(options.seed, options.difficulty)
    try:
        scene = world.scene
        assistant = Assistant(
            GoalPredictor(scene.goal_set()),
            arbitration_from_spec(options.arbitration),
            p_policy(options.policy, scene),
        )
        rng = np.random.default_rng([seed, 0])
        spent, done, acting = 0.0, 0, _Acting()
        while done < ticks:
            goal = int(rng.integers(len(scene.objects)))
            params = sample_user(STRATEGIES[done % len(STRATEGIES)], rng)
            acting.user = SimulatedUser(params, scene, goal, rng, world.control_dt)
            began = time.process_time()
            demo = run_episode(world, assistant, acting, max_time=10.0)
            spent += time.process_time() - began
            done += demo["ticks"]
        assistant.close()
        return (spent - acting.seconds) * 1e3 / done
    finally:
        world.close()


class _Acting:
    """A simulated user whose acting's CPU time is counted apart."""

    def __init__(self):
        self.user: SimulatedUser | None = None
        self.seconds = 0.0

    def act(self, seen: Observation):
        began = time.process_time()
        try:
            return self.user.act(seen)
        finally:
            self.seconds += time.process_time() - began


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--seconds", type=number(0.0, strict=True), default=5.0, help="seconds per point (5)"
    )
    parser.add_argument("--step", type=integer(1), default=4, help="sessions added per point (4)")
    parser.add_argument("--max-sessions", type=integer(1), default=40, help="the most tried (40)")
    parser.add_argument(
        "--instances",
        type=integer(1, 8),
        default=1,
        help="assist services sharing the users (1); above 1, the sweep is run with one and "
        "then with these, and one of them is killed to time its users' handover",
    )
    parser.add_argument(
        "--profile",
        metavar="DIR",
        type=Path,
        help="each service's CPU profile from when they are ready (services/profiling.py)",
    )


def main(options: argparse.Namespace) -> dict:
    def show(point: dict) -> None:
        if not options.json:
            print(
                f"{point['instances']} assist  {point['sessions']:>3} sessions  "
                f"p50 {point['p50_ms']:.2f} ms  "
                f"p99 {point['p99_ms']:.2f} ms  lost {point['lost']}  "
                f"{'held' if point['held'] else 'NOT held'}",
                file=sys.stderr,
                flush=True,
            )

    return run(
        options.seconds,
        options.step,
        options.max_sessions,
        verbose=options.verbose,
        on_point=show,
        profile=options.profile,
        instances=options.instances,
    )


@contextlib.contextmanager
def _services(instances: int, verbose: bool, profile: Path | None, routed: bool = False):
    """The session services with `instances` assist services (each its own process, outbox
    and port), and a client session on all of them; yields (zsession, the supervisors).
    `routed`: every process a client of a Zenoh router (a lab's network) instead of peers."""
    with contextlib.ExitStack() as held:
        router = [held.enter_context(local_router())] if routed else []
        mode = {"mode": "client", "connect": router} if routed else {}
        first = held.enter_context(
            Supervisor.on_free_ports(SESSION_SERVICES, verbose=verbose, profile=profile, **mode)
        )
        first.wait_ready()
        more = [
            held.enter_context(
                Supervisor.on_free_ports(
                    ("assist",), verbose=verbose, **(mode or {"connect": first.client_endpoints()})
                )
            )
            for _ in range(instances - 1)
        ]
        endpoints = [e for s in (first, *more) for e in s.client_endpoints()]
        config = zenoh_config(connect=list(dict.fromkeys(endpoints)), mode=first.client_mode())
        zsession = held.enter_context(zenoh.open(config))
        wait_for_services(zsession)
        _wait_for_instances(zsession, instances)
        yield zsession, [first, *more]


def _wait_for_instances(zsession: zenoh.Session, instances: int, timeout: float = 60.0) -> None:
    """Until `instances` assist instances are alive and each sees all the others."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        stats = every_instance_stats(zsession, "assist")
        if len(stats) == instances and all(len(s["instances"]) == instances for s in stats):
            return
        time.sleep(0.1)
    raise TimeoutError(f"{instances} assist instances did not all see each other")


def _pids(supervisors: list[Supervisor]) -> dict[str, int]:
    pids: dict[str, int] = {}
    for index, supervisor in enumerate(supervisors):
        for name, proc in supervisor.procs.items():
            pids[name if index == 0 else f"{name}-{index + 1}"] = proc.pid
    return pids


def sweep(
    instances: int,
    seconds: float,
    step: int,
    max_sessions: int,
    seed: int,
    verbose: bool,
    on_point=None,
    profile: Path | None = None,
) -> tuple[list[dict], int]:
    """K = step, 2 step, ...: the curve, and the largest K held before two Ks in a row fail."""
    curve, held, failures = [], 0, 0
    with _services(instances, verbose, profile) as (zsession, supervisors):
        for k in range(step, max_sessions + 1, step):
            point = measure(zsession, k, seconds, seed, _pids(supervisors))
            point["instances"] = instances
            curve.append(point)
            if on_point is not None:
                on_point(point)
            if point["held"]:
                held, failures = k, 0
            else:
                failures += 1
                if failures == 2:
                    break
    return curve, held


def handover(instances: int, seed: int, verbose: bool, routed: bool = False) -> dict:
    """HANDOVER_SESSIONS sessions on `instances` assist instances; the one owning the most
    is killed (SIGKILL) while its users act: the seconds from the kill to the next command
    the robot accepts for each of its sessions (from another instance), the largest.
    `routed`: all through a router."""
    with (
        _services(instances, verbose, None, routed) as (zsession, _),
        ThreadPoolExecutor(4) as pool,
    ):
        users = list(pool.map(lambda i: _User(zsession, i, seed), range(HANDOVER_SESSIONS)))
        try:
            _drive(users, 1.0, pool)
            owner = {
                session: s["instance"]
                for s in every_instance_stats(zsession, "assist")
                for session in s["sessions"]
            }
            victim = max(set(owner.values()), key=list(owner.values()).count)
            pid = int(victim.rpartition("-")[2])
            taken = [u for u in users if owner.get(f"{u.client.user}/{u.client.session}") == victim]
            stop = threading.Event()
            driving = threading.Thread(target=_drive_until, args=(users, stop, pool), daemon=True)
            driving.start()
            time.sleep(0.5)
            os.kill(pid, signal.SIGKILL)
            killed = time.monotonic()
            time.sleep(0.05)  # commands the victim put just before it died have landed
            before = {
                u: robot_stats(zsession, u.client.user, u.client.session)["commands"] for u in taken
            }
            resumed: dict[_User, float] = {}
            while len(resumed) < len(taken) and time.monotonic() - killed < HANDOVER_WAIT_S:
                for u in taken:
                    if u in resumed:
                        continue
                    commands = robot_stats(zsession, u.client.user, u.client.session)["commands"]
                    if commands > before[u]:
                        resumed[u] = time.monotonic() - killed
                time.sleep(0.02)
            stop.set()
            driving.join()
            # the killed one restarted (its outbox sends the cut episodes on), then all stop
            with contextlib.suppress(TimeoutError):
                _wait_for_instances(zsession, instances, timeout=30.0)
        finally:
            for u in users:
                with contextlib.suppress(ProtocolError):
                    u.states.undeclare()
                    u.client.end()
                u.client.close()
    return {
        "handover_s": max(resumed.values()) if len(resumed) == len(taken) else None,
        "handover_sessions": len(taken),
        "handover_resumed": len(resumed),
    }


def _drive_until(users: list[_User], stop: threading.Event, pool: ThreadPoolExecutor) -> None:
    while not stop.is_set():
        _drive(users, 0.1, pool)


def run(
    seconds: float = 5.0,
    step: int = 4,
    max_sessions: int = 40,
    seed: int = 0,
    verbose: bool = False,
    on_point=None,
    profile: Path | None = None,
    instances: int = 1,
) -> dict:
    curve, held = sweep(1, seconds, step, max_sessions, seed, verbose, on_point, profile)
    at_8 = next((point for point in curve if point["sessions"] == 8), None)
    per_input = at_8["cpu_ms_per_input"] if at_8 is not None else {}
    in_process = in_process_ms(seed)
    figures = {
        "sessions_held": held,
        "p99_limit_ms": P99_LIMIT_MS,
        "seconds_per_point": seconds,
        "curve": curve,
        "cpu_ms_per_input": per_input,  # at K=8, by service process
        "cpu_ms_per_input_in_process": in_process,
        "cpu_ratio_to_in_process": sum(per_input.values()) / in_process if per_input else None,
        "instances": instances,
    }
    if instances > 1:
        more, held_more = sweep(instances, seconds, step, max_sessions, seed, verbose, on_point)
        figures.update(
            sessions_held=held_more,
            sessions_held_one_instance=held,
            instances_ratio=held_more / held if held else None,
            curve_one_instance=curve,
            curve=more,
            **handover(instances, seed, verbose),
            **{f"router.{k}": v for k, v in handover(instances, seed, verbose, True).items()},
        )
    return figures
