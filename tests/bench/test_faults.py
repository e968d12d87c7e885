"""`assist bench faults` in short form: its keys, and what must hold whatever the machine's
speed (no timing is asserted)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


def faults(*flags: str) -> dict:
    result = subprocess.run(
        [sys.executable, "-m", "cli", "bench", "faults", "--json", "--no-progress", *flags],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=600,
    )
    assert result.returncode == 0, result.stderr[-3000:]
    return json.loads(result.stdout)


def test_the_limits_and_deadman_parts_measure_what_they_name():
    """The limits themselves are tested in process, deterministically (tests/sim/test_world.py):
    here the arm may touch the table, where a contact can fling a joint (docs/services.md)."""
    figures = faults("--only", "limits,deadman", "--seconds", "4", "--trials", "3")
    limits = figures["limits"]
    assert limits["windows"] > 100
    assert 0 <= limits["velocity_violations"] <= limits["windows"]
    assert 0 < limits["max_velocity_ratio"] < 10 and 0 < limits["max_hand_speed_mps"] < 10
    deadman = figures["deadman"]
    assert deadman["trials"] == 3
    assert deadman["still_ms_p99"] < float("inf")  # it did stop, every time
    assert set(figures["targets"]) >= {"limits.velocity_violations", "deadman.still_ms_p99"}


@pytest.mark.slow
def test_no_demo_is_lost_or_stored_twice_when_the_learner_and_assist_are_killed():
    demos = faults("--only", "demos", "--learner-kills", "3", "--assist-kills", "1")["demos"]
    assert demos["sent"] > 0
    assert demos["lost"] == 0
    assert demos["duplicated"] == 0
    assert demos["stored"] == demos["sent"]


@pytest.mark.slow
def test_order_and_leases_hold_under_four_users_and_killed_processes():
    flags = ("--switches", "2", "--clients", "2", "--orphans", "1")
    figures = faults("--only", "order,leases", *flags)
    assert figures["order"]["switches"] == 8 and figures["order"]["violations"] == 0
    assert figures["leases"]["leaked_sessions"] == 0
    assert figures["leases"]["leaked_worlds"] == 0
