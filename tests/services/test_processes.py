"""Processes coming and going: `assist up` and Ctrl-C, a robot service killed and back,
and everything as clients of a router. Each set of services started here has a store of its
own (`--db`): the session-wide services' goal-learner holds $ASSIST_DB's writer lock."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
import urllib.request
from pathlib import Path

import numpy as np
import pytest
import zenoh

from clients.session import SessionClient
from clients.simulated import SimulatedSession
from protocols.messages import BELIEF, ERROR, STATE, SessionOptions
from protocols.teleop import UserInput
from services.bus import zenoh_config
from services.ports import PortLease, reserve_ports
from services.registry import SERVICE_NAMES
from services.supervisor import Supervisor, local_router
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


def start_up(ports: PortLease, *extra: str) -> tuple[subprocess.Popen, dict[str, int], list[str]]:
    """`assist up` in its own process group, as a terminal runs it, listening on two of the
    held `ports`; (process, pids, endpoints)."""
    endpoints = ports.endpoints()[:2]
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


def own_store(folder: Path) -> dict[str, list[str]]:
    """A goal-learner's flags for a store of its own in `folder`."""
    return {"goal-learner": ["--db", str(folder / "assist.db")]}


def test_assist_up_runs_a_session_and_ctrl_c_leaves_no_process(tmp_path):
    """With --ui: the browser pages too, on the port they bound (docs/ui.md)."""
    ports = reserve_ports(2)
    db = str(tmp_path / "assist.db")
    proc, pids, endpoints = start_up(ports, "--db", db, "--ui", "--ui-port", "0")
    try:
        assert set(pids) == set(SERVICE_NAMES)
        line = proc.stdout.readline()
        assert line.startswith("participants: http://127.0.0.1:"), line
        root = line.split()[1].split("?")[0]
        with urllib.request.urlopen(root, timeout=10) as reply:
            assert b"participant.js" in reply.read()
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
        ports.release()


def test_a_robot_killed_mid_session_is_noticed_and_the_session_resumes(tmp_path):
    supervisor = Supervisor.on_free_ports(
        extra=own_store(tmp_path), log_path=tmp_path / "services.log"
    )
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
def test_services_as_clients_of_a_router_end_to_end(tmp_path):
    with (
        local_router() as router,
        Supervisor(
            endpoints={}, mode="client", connect=[router], extra=own_store(tmp_path)
        ) as supervisor,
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


def test_assist_up_refuses_ports_already_in_use_and_says_by_what(tmp_path):
    import socket

    # every endpoint from a block of our own, outside the kernel's ephemeral range, so that
    # no other program's connection can be on the ports next to the squatted one
    with reserve_ports(len(SERVICE_NAMES)) as ports, socket.socket() as squatter:
        port = ports.base
        squatter.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # past a TIME_WAIT
        squatter.bind(("127.0.0.1", port))  # not an assist service
        squatter.listen()
        listen = [a for e in ports.endpoints() for a in ("-l", e)]
        result = subprocess.run(
            [sys.executable, "-m", "cli", "up", *listen],
            capture_output=True,
            text=True,
            cwd=ROOT,
            timeout=60,
        )
    assert result.returncode == 1
    assert f"tcp/127.0.0.1:{port} in use by a program that is not an assist service" in (
        result.stderr
    )
    with Supervisor.on_free_ports(extra=own_store(tmp_path)) as running:  # a first `assist up`
        running.wait_ready()
        endpoints = [running.endpoints[name] for name in SERVICE_NAMES]
        result = subprocess.run(
            [sys.executable, "-m", "cli", "up", *[a for e in endpoints for a in ("-l", e)]],
            capture_output=True,
            text=True,
            cwd=ROOT,
            timeout=60,
        )
        pids = {name: proc.pid for name, proc in running.procs.items()}
    assert result.returncode == 1 and len(result.stderr.strip().splitlines()) == 1
    for name, pid in pids.items():
        assert f"{name} (pid {pid})" in result.stderr


def test_a_service_that_dies_at_start_is_given_up_with_its_reason(tmp_path):
    broken = Supervisor.on_free_ports(
        extra={"robot": ["--no-such-flag"], **own_store(tmp_path)},
        log_path=tmp_path / "services.log",
    )
    broken.start()
    try:
        started = time.monotonic()
        with pytest.raises(RuntimeError) as info:
            broken.wait_ready(timeout=60)
        assert time.monotonic() - started < 30
    finally:
        broken.stop()
    message = str(info.value)
    assert "robot exited with 2 at start 3 times in a row" in message
    assert "unrecognized arguments: --no-such-flag" in message
    assert broken.restarted["robot"] == 2


def test_simulated_users_get_a_store_of_their_own(tmp_path):
    from services.store import Store

    own = tmp_path / "sim.db"
    default = tmp_path / "yours.db"  # the user's own store, which no other test writes
    env = {**os.environ, "ASSIST_DB": str(default)}
    command = [sys.executable, "-m", "cli", "simulate", "--users", "1", "--episodes", "2"]
    result = subprocess.run(
        [*command, "--json", "--db", str(own)], capture_output=True, text=True, cwd=ROOT, env=env
    )
    assert result.returncode == 0, result.stderr
    assert f"their store: {own}" in result.stderr
    with Store(own) as store:
        assert store.users() == ["sim-direct-0-0"]
        assert len(store.demos("sim-direct-0-0")) == 2
        assert store.sessions("sim-direct-0-0")[0]["outcome"] == "ended"
    again = subprocess.run([*command, "--json"], capture_output=True, text=True, cwd=ROOT, env=env)
    assert again.returncode == 0 and "(temporary: --db FILE keeps it)" in again.stderr
    assert not default.exists()  # neither run touched the user's own store
    assert json.loads(again.stdout) == json.loads(result.stdout)  # nothing learned carried over
