"""Stopping under load: how long Ctrl-C on `assist up` takes, and whether any service
needed the SIGKILL fallback.

Each cycle starts every service on free loopback ports (the goal-learner with a store of
its own under a temporary folder), puts them under load (LOAD_USERS real-clock sessions,
simulated users acting at 100 Hz, as `assist bench load` drives them, and one more client
opening and ending sessions on hard scenes, so that a world is often being built and
queries are in flight), and then stops them as Ctrl-C in a terminal running `assist up`
in one process group would: a SIGINT to every service (what a terminal sends a whole group,
or systemd a whole cgroup), and at once Supervisor.stop() (its own SIGINT to each service,
SIGKILL to any still there after STOP_GRACE_S), while the users go on sending. A cycle's
figure is the wall time from the stop to every service gone; the SIGKILL fallbacks are
counted by the supervisor (`sigkills`).
"""

from __future__ import annotations

import contextlib
import itertools
import os
import signal
import tempfile
import threading
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import zenoh

from bench.common import percentiles
from bench.load import RATE_HZ, _User
from clients.session import SessionClient, wait_for_services
from protocols.messages import SessionOptions
from protocols.pacing import CycleTimer
from protocols.schema import ProtocolError
from protocols.teleop import UserInput
from services.bus import zenoh_config
from services.supervisor import Supervisor

LOAD_USERS = 4
LOAD_S = 2.0  # seconds of load before the stop
CHURN_INPUTS = 30  # inputs a churning session gets before it ends


def _drive(users: list[_User], pool: ThreadPoolExecutor, stop: threading.Event) -> None:
    """Every user at 100 Hz until `stop`; a user whose services went away is dropped."""
    timer = CycleTimer(1.0 / (RATE_HZ * len(users)), max_lag_s=None)
    active = list(users)
    while active and not stop.is_set():
        for user in list(active):
            timer.wait()
            try:
                user.tick(pool)
            except Exception:  # the services are stopping under it
                active.remove(user)


def _churn(zsession: zenoh.Session, seed: int, stop: threading.Event) -> None:
    """Sessions on hard scenes started, driven briefly and ended, one after another, until
    `stop` (or until the services go)."""
    for n in itertools.count():
        if stop.is_set():
            return
        options = SessionOptions(seed=seed * 100 + n, difficulty="hard", clock="real")
        try:
            client = SessionClient.start(zsession, "stop-churn", options)
            try:
                for _ in range(CHURN_INPUTS):
                    client.send(UserInput(np.array([0.03, 0.0, 0.0]), np.zeros(3)))
                    if stop.wait(1.0 / RATE_HZ):
                        return
                client.end()
            finally:
                client.close()
        except ProtocolError:
            return


def stop_cycle(folder: Path, seed: int, cycle: int, supervisor_factory=None) -> tuple[float, int]:
    """One cycle: (seconds from the stop to every service gone, SIGKILL fallbacks)."""
    factory = supervisor_factory or Supervisor.on_free_ports
    supervisor = factory(
        extra={"goal-learner": ["--db", str(folder / f"cycle-{cycle}.db")]},
        log_path=folder / "services.log",
    )
    supervisor.start()
    stopped: float | None = None
    try:
        supervisor.wait_ready()
        config = zenoh_config(connect=supervisor.client_endpoints())
        with zenoh.open(config) as zsession:
            wait_for_services(zsession)
            pool = ThreadPoolExecutor(LOAD_USERS, thread_name_prefix="stop-load")
            cycle_seed = seed * 1000 + cycle
            users = list(pool.map(lambda i: _User(zsession, i, cycle_seed), range(LOAD_USERS)))
            halt = threading.Event()
            driver = threading.Thread(target=_drive, args=(users, pool, halt), daemon=True)
            churn = threading.Thread(target=_churn, args=(zsession, cycle_seed, halt), daemon=True)
            driver.start()
            churn.start()
            try:
                time.sleep(LOAD_S)
                started = time.monotonic()
                for proc in supervisor.procs.values():  # the terminal's Ctrl-C to the group
                    with contextlib.suppress(ProcessLookupError):
                        os.kill(proc.pid, signal.SIGINT)
                supervisor.stop()
                stopped = time.monotonic() - started
            finally:
                halt.set()
                driver.join(timeout=5)
                churn.join(timeout=5)
                pool.shutdown(wait=False, cancel_futures=True)
                for user in users:
                    with contextlib.suppress(Exception):
                        user.states.undeclare()
                        user.client.close()
    finally:
        if stopped is None:
            supervisor.stop()
    return stopped, supervisor.sigkills


def stop_cycles(cycles: int, seed: int, progress: Callable[[int, int], None] | None = None) -> dict:
    """`cycles` start-load-stop cycles: the p99 and each cycle's stop time (seconds), and
    how many services needed the SIGKILL fallback in all."""
    stop_s: list[float] = []
    fallbacks = 0
    with tempfile.TemporaryDirectory(prefix="assist-stop-") as folder:
        for cycle in range(cycles):
            elapsed, killed = stop_cycle(Path(folder), seed, cycle)
            stop_s.append(elapsed)
            fallbacks += killed
            if progress is not None:
                progress(cycle + 1, cycles)
    (p99,) = percentiles(stop_s, 99)
    return {"p99_s": p99, "sigkill_fallbacks": fallbacks, "cycles": cycles, "stop_s": stop_s}
