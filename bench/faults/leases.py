"""Leases: sessions end when their client goes, and worlds when their assist service goes.

Clients: `clients` times, a client process starts a real-clock session, drives it for a
moment and is killed (SIGKILL). Assist services: `assist_kills` times, a client process
starts a session and the assist service is killed under it (the supervisor restarts it).
After GRACE_S (the robot keeps a gone assist service's worlds ADOPT_S for another to take
over), a session still listed by the assist service or a world still open in the robot
service counts as leaked.
"""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import time

import zenoh

from bench.common import service_stats, wait_restarted
from services.robot import ADOPT_S
from services.supervisor import ROOT, Supervisor, die_with_parent

GRACE_S = ADOPT_S + 1.0
CLIENT = """
import sys, time
import numpy as np, zenoh
from clients.session import SessionClient
from protocols.messages import SessionOptions
from protocols.teleop import UserInput
from services.bus import zenoh_config
endpoints, user = sys.argv[1].split(","), sys.argv[2]
with zenoh.open(zenoh_config(connect=endpoints)) as z:
    client = SessionClient.start(z, user, SessionOptions(clock="real"))
    print(client.session, flush=True)
    while True:
        client.send(UserInput(np.array([0.01, 0.0, 0.0]), np.zeros(3)))
        time.sleep(0.01)
"""


def _client(endpoints: list[str], user: str) -> tuple[subprocess.Popen, str]:
    """A client process with a running session: (its process, user/session)."""
    proc = subprocess.Popen(
        [sys.executable, "-c", CLIENT, ",".join(endpoints), user],
        stdout=subprocess.PIPE,
        text=True,
        cwd=ROOT,
        preexec_fn=die_with_parent,
    )
    session = proc.stdout.readline().strip()
    if not session:
        proc.kill()
        raise RuntimeError(f"the client of {user} did not start (exit {proc.wait()})")
    time.sleep(0.3)  # it drives a little
    return proc, f"{user}/{session}"


def _kill(proc: subprocess.Popen) -> None:
    with contextlib.suppress(ProcessLookupError):
        proc.send_signal(signal.SIGKILL)
    proc.wait()


def lease_faults(
    zsession: zenoh.Session, supervisor: Supervisor, clients: int, assist_kills: int, seed: int
) -> dict:
    endpoints = supervisor.client_endpoints()
    gone_clients, orphaned = [], []
    for i in range(clients):
        proc, name = _client(endpoints, f"lease-{seed}-c{i}")
        _kill(proc)
        gone_clients.append(name)
    for i in range(assist_kills):
        proc, name = _client(endpoints, f"lease-{seed}-a{i}")
        assist = supervisor.procs["assist"].pid
        os.kill(assist, signal.SIGKILL)
        wait_restarted(zsession, supervisor, "assist", assist)
        _kill(proc)
        orphaned.append(name)
    time.sleep(GRACE_S)
    in_assist = set(service_stats(zsession, "assist")["sessions"])
    in_robot = set(service_stats(zsession, "robot")["sessions"])
    every = gone_clients + orphaned
    return {
        "leaked_sessions": sum(name in in_assist for name in every),
        "leaked_worlds": sum(name in in_robot for name in every),
        "clients_killed": clients,
        "assist_kills": assist_kills,
    }
