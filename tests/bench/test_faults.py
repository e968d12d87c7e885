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
    """A short run of the bench's input (extreme twists, bursts, joint targets into the
    table and the objects) passes no limit: positions, velocities, accelerations and jerks
    all held. The same kind of input without the rate limiter breaks the acceleration limit
    (tests/sim/test_world.py, in process)."""
    figures = faults("--only", "limits,deadman", "--seconds", "4", "--trials", "3")
    limits = figures["limits"]
    assert limits["windows"] > 100
    for name in ("position", "velocity", "acceleration", "jerk"):
        assert limits[f"{name}_violations"] == 0, name
    assert limits["max_position_excess_rad"] == 0.0
    assert 0.5 < limits["max_velocity_ratio"] <= 1.0  # it moved, and fast
    assert 0 < limits["max_acceleration_ratio"] <= 1.0
    assert 0 < limits["max_hand_speed_mps"] <= limits["hand_speed_cap_mps"]
    deadman = figures["deadman"]
    assert deadman["trials"] == 3
    assert deadman["still_ms_p99"] < float("inf")  # it did stop, every time
    assert deadman["braking_ms_p50"] > 0
    assert set(figures["targets"]) >= {
        "limits.acceleration_violations",
        "deadman.still_after_braking_ms_p99",
    }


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
