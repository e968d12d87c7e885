"""Processes coming and going: `assist up` and Ctrl-C, a robot service killed and back,
and everything as clients of a router."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import zenoh

from clients.session import SessionClient
from clients.simulated import SimulatedSession
from protocols.messages import BELIEF, ERROR, STATE, SessionOptions
from protocols.teleop import UserInput
from services.bus import zenoh_config
from services.registry import SERVICE_NAMES
from services.supervisor import Supervisor, free_port_base, local_router
from sim.episode import EpisodeSpec
from sim.users import sample_user
from tests.services.conftest import Inbox

ROOT = Path(__file__).resolve().parents[2]


def alive(pid: int) -> bool:
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except FileNotFoundError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"


def start_up(*extra: str) -> tuple[subprocess.Popen, dict[str, int], list[str]]:
    """`assist up` in its own process group, as a terminal runs it; (process, pids, endpoints)."""
    base = free_port_base()
    endpoints = [f"tcp/127.0.0.1:{base}", f"tcp/127.0.0.1:{base + 1}"]
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "cli",
            "up",
            "-l",
            endpoints[0],
            "-l",
            endpoints[1],
            *extra,
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
        cwd=ROOT,
        start_new_session=True,
    )
    pids = {}
    for line in proc.stdout:
        if line.startswith("ready"):
            break
        name, _, pid, *_ = line.split()
        pids[name] = int(pid)
    else:
        raise AssertionError(f"assist up ended early: {proc.wait()}")
    return proc, pids, endpoints


def test_assist_up_runs_a_session_and_ctrl_c_leaves_no_process():
    proc, pids, endpoints = start_up()
    try:
        assert set(pids) == set(SERVICE_NAMES)
        with zenoh.open(zenoh_config(connect=endpoints)) as zs:
            options = SessionOptions(seed=6, arbitration="timid", clock="sim")
            session = SimulatedSession(zs, "judy", options)
            params = sample_user("over", np.random.default_rng(3))
            (result,) = session.run([EpisodeSpec(params, 0, "timid", 5)])
            assert result.success
        os.killpg(proc.pid, signal.SIGINT)  # what Ctrl-C in the terminal does
        started = time.monotonic()
        proc.wait(timeout=5)
        elapsed = time.monotonic() - started
        while any(alive(p) for p in pids.values()) and time.monotonic() - started < 2.5:
            time.sleep(0.05)
        assert elapsed < 2.0 + 0.5, elapsed
        assert not [n for n, p in pids.items() if alive(p)]
        assert proc.returncode == 0
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)


def test_a_robot_killed_mid_session_is_noticed_and_the_session_resumes(tmp_path):
    supervisor = Supervisor.on_free_ports(log_path=tmp_path / "services.log")
    supervisor.start()
    try:
        supervisor.wait_ready()
        with zenoh.open(zenoh_config(connect=supervisor.client_endpoints())) as zs:
            states: list[dict] = []
            client = SessionClient.start(
                zs,
                "mallory",
                SessionOptions(seed=3, arbitration="none"),
                subscriptions={"state": lambda p: states.append(STATE.parse(p))},
            )
            errors = Inbox(zs, client.keys["error"])
            beliefs = Inbox(zs, client.keys["belief"])
            stop = threading.Event()

            def steer():
                while not stop.is_set():
                    client.send(UserInput(np.array([0.03, 0.0, 0.0]), np.zeros(3)))
                    time.sleep(0.01)

            driver = threading.Thread(target=steer)
            driver.start()
            try:
                time.sleep(1.0)
                before = states[-1]
                old_pid = supervisor.procs["robot"].pid
                os.kill(old_pid, signal.SIGKILL)
                error = errors.wait(lambda p: (e := ERROR.parse(p))["code"] == "unavailable" and e)
                assert error is not None and error["service"] == "assist"
                assert beliefs.wait(lambda p: BELIEF.parse(p)["status"] == "holding")
                deadline = time.monotonic() + 30
                while time.monotonic() < deadline:
                    if supervisor.procs["robot"].pid != old_pid and states[-1]["tick"] > 0:
                        resumed = [s for s in states if s["time"] > before["time"] + 0.3]
                        if resumed:
                            break
                    time.sleep(0.1)
                else:
                    pytest.fail("the session did not resume")
                # the arm went on from where it was, not from the start pose
                assert (
                    np.linalg.norm(np.subtract(resumed[0]["position"], before["position"])) < 0.05
                )
                assert resumed[-1]["position"][0] > before["position"][0]
            finally:
                stop.set()
                driver.join()
                errors.close()
                beliefs.close()
                client.end()
                client.close()
        assert supervisor.restarts == 1
    finally:
        started = time.monotonic()
        supervisor.stop()
        assert time.monotonic() - started < 3.0
    assert all(p.poll() is not None for p in supervisor.procs.values())


@pytest.mark.slow
def test_services_as_clients_of_a_router_end_to_end():
    with (
        local_router() as router,
        Supervisor(endpoints={}, mode="client", connect=[router]) as supervisor,
    ):
        supervisor.wait_ready()
        with zenoh.open(zenoh_config(connect=[router], mode="client")) as zs:
            options = SessionOptions(
                seed=8, difficulty="hard", arbitration="aggressive", clock="sim"
            )
            session = SimulatedSession(zs, "niaj", options)
            params = sample_user("direct", np.random.default_rng(4))
            (result,) = session.run([EpisodeSpec(params, 0, "aggressive", 9)])
            assert session.demos[0]["outcome"] in ("closed", "ended")
            assert result.ticks > 50
