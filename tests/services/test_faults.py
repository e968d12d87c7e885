"""Nothing lost: order kept between a session's inputs and queries, sessions that end with
their client, demos that survive the assist service's death (issue 13, in short form)."""

import os
import signal
import sqlite3
import time

import numpy as np
import zenoh

from bench.common import service_stats
from bench.faults.leases import lease_faults
from clients.session import SessionClient, wait_for_services
from protocols.messages import DEMO, INPUT, SessionOptions
from protocols.teleop import UserInput
from services.bus import zenoh_config
from services.supervisor import Supervisor


def _wait(condition, timeout: float = 15.0) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if condition():
            return True
        time.sleep(0.05)
    return False


def test_a_close_then_at_once_the_next_episode_closes_the_old_one(zsession):
    demos: dict[int, str] = {}
    client = SessionClient.start(
        zsession,
        "ordered",
        SessionOptions(clock="real"),
        subscriptions={"demo": lambda p: demos.__setitem__(*_outcome(p))},
    )
    try:
        for _ in range(3):
            for _ in range(30):
                client.send(UserInput(np.array([0.02, 0.0, 0.0]), np.zeros(3)))
                time.sleep(0.005)
            closing = client.episode
            client.send(UserInput.still(close=True))
            client.next_episode()  # no pause: `after` keeps it behind the close
            assert _wait(lambda e=closing: e in demos)
            assert demos[closing] == "closed"
        client.end()
    finally:
        client.close()


def _outcome(payload: bytes) -> tuple[int, str]:
    demo = DEMO.parse(payload)
    return demo["episode"], demo["outcome"]


def test_an_input_sent_before_the_episode_switch_is_dropped_not_refused(zsession):
    errors = []
    client = SessionClient.start(
        zsession,
        "stale",
        SessionOptions(clock="real"),
        subscriptions={"error": errors.append},
    )
    try:
        for _ in range(5):
            client.send(UserInput(np.array([0.01, 0.0, 0.0]), np.zeros(3)))
        client.next_episode()  # after = 4
        before = service_stats(zsession, "assist")["counters"].get("stale_inputs", 0)
        late = INPUT.dump(linear=[0.01, 0.0, 0.0], seq=3)  # as if overtaken on the way
        zsession.put(client.keys["input"], late)
        assert _wait(
            lambda: (
                service_stats(zsession, "assist")["counters"].get("stale_inputs", 0) == before + 1
            )
        )
        assert errors == []
        client.end()
    finally:
        client.close()


def test_a_killed_client_leaves_no_session_and_no_world(services, zsession):
    figures = lease_faults(zsession, services, clients=2, assist_kills=0, seed=7)
    assert figures["leaked_sessions"] == 0
    assert figures["leaked_worlds"] == 0


def test_a_client_that_closes_without_ending_ends_its_session(zsession):
    client = SessionClient.start(zsession, "closer", SessionOptions(clock="real"))
    name = f"{client.user}/{client.session}"
    client.send(UserInput(np.array([0.01, 0.0, 0.0]), np.zeros(3)))
    assert name in service_stats(zsession, "assist")["sessions"]
    client.close()  # its lease goes
    assert _wait(lambda: name not in service_stats(zsession, "assist")["sessions"])
    assert _wait(lambda: name not in service_stats(zsession, "robot")["sessions"])


def test_the_episode_an_assist_service_dies_in_reaches_the_store_cut_short(tmp_path):
    db = tmp_path / "assist.db"
    supervisor = Supervisor.on_free_ports(
        extra={"goal-learner": ["--db", str(db)]}, log_path=tmp_path / "services.log"
    )
    with supervisor:
        supervisor.wait_ready()
        with zenoh.open(zenoh_config(connect=supervisor.client_endpoints())) as zsession:
            wait_for_services(zsession, timeout=30.0)
            states = []
            client = SessionClient.start(
                zsession,
                "doomed",
                SessionOptions(clock="sim"),
                subscriptions={"state": states.append},
            )
            try:
                for tick in range(120):  # lockstep: answer each state
                    client.send(UserInput(np.array([0.02, 0.0, 0.0]), np.zeros(3)), tick=tick)
                    assert _wait(lambda n=tick: len(states) > n, 10.0)
                os.kill(supervisor.procs["assist"].pid, signal.SIGKILL)

                def stored() -> list:
                    if not db.exists():
                        return []
                    with sqlite3.connect(db) as store:
                        return store.execute(
                            "SELECT outcome, ticks FROM demos WHERE user = 'doomed'"
                        ).fetchall()

                assert _wait(lambda: stored() != [], 60.0)
                [(outcome, ticks)] = stored()
                assert outcome == "cut_short"
                assert 100 <= ticks <= 120  # journalled every 50 ticks, the rest at its end
            finally:
                client.close()
