"""Demos delivered exactly once while the goal-learner and the assist service are killed.

Every service on free loopback ports (the goal-learner with a store of its own). Simulated
users (sim/users.py, strategies in turn) run sessions of short episodes on the simulated
clock without pause, and this process watches every demo the assist service publishes. In
the meantime a SIGKILL hits the goal-learner `learner_kills` times and the assist service
`assist_kills` times, in a seeded random order, each a random 0.2-2 s after the victim is
back (the supervisor restarts it). Then the users stop, and once the assist service's
outbox is empty the store is read:

- sent: the demos published (each is in the assist service's outbox before it is);
- stored: those of them in the store; lost: sent, never stored;
- duplicated: demo ids stored twice, plus model versions beyond one per demo learned from;
- cut_short: the demos of episodes the assist service died in, as its successor sent them.
"""

from __future__ import annotations

import contextlib
import os
import signal
import sqlite3
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import zenoh

from bench.common import service_stats, wait_restarted
from clients.session import wait_for_services
from clients.simulated import simulate_users
from protocols import keys
from protocols.messages import SessionOptions
from protocols.schema import ProtocolError, loads
from services.bus import zenoh_config
from services.supervisor import Supervisor

USERS = 2
EPISODES = 3
DRAIN_S = 120.0  # the outbox must empty within this long once the kills are over


def _stream(zsession, stop: threading.Event, seed: int, broken: list[int]) -> None:
    """Sessions of simulated users one round after another until `stop`."""
    options = SessionOptions(clock="sim", arbitration="timid", difficulty="easy")
    round_ = 0
    while not stop.is_set():
        round_ += 1
        try:
            simulate_users(zsession, USERS, EPISODES, options, seed * 10_000 + round_)
        except Exception:  # a killed assist service took the sessions with it
            broken[0] += 1
            with contextlib.suppress(ProtocolError):
                wait_for_services(zsession, timeout=30.0)


def _outbox(zsession) -> dict:
    return service_stats(zsession, "assist")["outbox"]


def demo_faults(learner_kills: int, assist_kills: int, seed: int, progress=None) -> dict:
    rng = np.random.default_rng(seed)
    victims = ["goal-learner"] * learner_kills + ["assist"] * assist_kills
    rng.shuffle(victims)
    folder = Path(tempfile.mkdtemp(prefix="assist-faults-"))
    db = folder / "assist.db"
    sent: dict[str, str] = {}
    lock = threading.Lock()

    def on_demo(sample: zenoh.Sample) -> None:
        demo = loads(sample.payload.to_bytes())  # the header is all this needs
        with lock:
            sent[demo["demo_id"]] = demo["outcome"]

    supervisor = Supervisor.on_free_ports(
        extra={"goal-learner": ["--db", str(db)]}, log_path=folder / "services.log"
    )
    with supervisor:
        supervisor.wait_ready()
        config = zenoh_config(connect=supervisor.client_endpoints())
        with zenoh.open(config) as zsession:
            watch = zsession.declare_subscriber(keys.every_session("demo"), on_demo)
            stop, broken = threading.Event(), [0]
            users = threading.Thread(target=_stream, args=(zsession, stop, seed, broken))
            users.start()
            try:
                for done, name in enumerate(victims, 1):
                    time.sleep(float(rng.uniform(0.2, 2.0)))
                    pid = supervisor.procs[name].pid
                    with contextlib.suppress(ProcessLookupError):
                        os.kill(pid, signal.SIGKILL)
                    wait_restarted(zsession, supervisor, name, pid)
                    if progress:
                        progress(done, len(victims))
            finally:
                stop.set()
                users.join()
            deadline = time.monotonic() + DRAIN_S
            while _outbox(zsession)["pending"] and time.monotonic() < deadline:
                time.sleep(0.5)
            outbox = _outbox(zsession)
            watch.undeclare()
    with contextlib.closing(sqlite3.connect(db)) as store:
        rows = store.execute("SELECT demo_id, outcome, weight FROM demos").fetchall()
        versions = store.execute("SELECT COUNT(*) FROM models").fetchone()[0]
    stored_ids = [r[0] for r in rows]
    learned = sum(1 for r in rows if r[2] > 0)
    with lock:
        published = set(sent)
    return {
        "sent": len(published),
        "stored": len(published & set(stored_ids)),
        "lost": len(published - set(stored_ids)),
        "duplicated": (len(stored_ids) - len(set(stored_ids))) + max(0, versions - learned),
        "cut_short": sum(1 for r in rows if r[1] == "cut_short"),
        "learner_kills": learner_kills,
        "assist_kills": assist_kills,
        "broken_rounds": broken[0],
        "outbox_left": outbox["pending"],
    }
