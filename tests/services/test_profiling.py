"""Profiles on request: each service sampled from outside (every thread, Zenoh's too) and
summarised when it stops."""

from __future__ import annotations

import json
import time

import zenoh

from protocols import keys
from services.bus import zenoh_config
from services.profiling import ROOT, busiest, kinds
from services.supervisor import Supervisor


def test_the_summary_counts_self_time_on_top_and_the_projects_own_anywhere():
    ours = f"_on_input ({ROOT}/services/assist.py:360)"  # absolute, or as it started
    lines = [
        f"Thread.run (threading.py:982);{ours};loads (json/__init__.py:346) 30",
        "Thread.run (threading.py:982);_on_input (services/assist.py:360) 10",
        "Thread.run (threading.py:982);wait (threading.py:320) 60",
        "not a stack line",
    ]
    total, leaves, own = busiest(lines)
    assert total == 100
    assert leaves[0] == ("wait (threading.py:320)", 60)
    assert own == [("_on_input (services/assist.py:360)", 40)]
    assert kinds(lines) == {"other": 0.6, "decode": 0.3, "services": 0.1}
    assert kinds(["Thread.run (threading.py:982) 5"]) == {"zenoh (native, its threads)": 1.0}


def test_a_profiled_service_leaves_its_samples_and_a_summary_when_it_stops(tmp_path):
    """Queries answered on Zenoh's own threads are in the samples (cProfile would miss
    them)."""
    folder = tmp_path / "profiles"
    with Supervisor.on_free_ports(services=("robot",), profile=folder) as supervisor:
        supervisor.wait_ready()
        pid = supervisor.procs["robot"].pid
        with zenoh.open(zenoh_config(connect=supervisor.client_endpoints())) as zsession:
            body = json.dumps({"schema": "assist.robot.open/1", "seed": "x" * 60_000}).encode()
            deadline = time.monotonic() + 2.0
            while time.monotonic() < deadline:  # refused: no such session, a bad body
                list(zsession.get(keys.robot_key("u", "s", "open"), payload=body, timeout=5))
    samples = folder / f"robot-{pid}.txt"
    assert samples.exists() and samples.stat().st_size > 0
    total, _, own = busiest(samples.read_text().splitlines(), top=100)
    assert total > 0
    assert any(frame.startswith("RobotService._on_control (services/robot.py") for frame, _ in own)
    assert f"== robot-{pid}:" in (folder / "summary.txt").read_text()
