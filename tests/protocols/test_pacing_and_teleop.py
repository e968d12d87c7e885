"""The loop pacer and the user seam."""

from __future__ import annotations

import time

import numpy as np
import pytest

from protocols.messages import INPUT
from protocols.pacing import CycleTimer
from protocols.teleop import Observation, UserInput


def test_a_cycle_timer_keeps_its_period_and_counts_late_cycles():
    timer = CycleTimer(0.01)
    started = time.monotonic()
    for _ in range(20):
        timer.wait()
    assert 0.18 <= time.monotonic() - started < 0.5
    time.sleep(0.03)  # a cycle that came 3 periods late
    timer.wait()
    assert timer.late >= 1 and timer.skipped == 0
    time.sleep(0.08)  # far behind: the next cycle is a period from now, no burst
    timer.wait()
    assert timer.skipped == 1 and 0 < timer.remaining() <= 0.01
    with pytest.raises(ValueError, match="period"):
        CycleTimer(0.0)


def test_a_timer_that_must_not_skip_catches_up():
    timer = CycleTimer(0.01, max_lag_s=None)
    time.sleep(0.1)
    timer.wait()
    assert timer.skipped == 0 and timer.remaining() < 0  # the next cycles are due at once


def test_an_input_is_the_wire_s_and_a_state_is_what_the_user_sees():
    command = UserInput(np.array([0.1, 0.0, -0.2]), np.array([0.0, 0.3, 0.0]))
    message = INPUT.parse(command.message(tick=4))
    assert message["linear"] == [0.1, 0.0, -0.2] and message["angular"] == [0.0, 0.3, 0.0]
    assert message["tick"] == 4 and message["close"] is False and message["sent_ns"] is None
    np.testing.assert_array_equal(command.twist, [0.1, 0.0, -0.2, 0.0, 0.3, 0.0])
    assert UserInput.still(close=True).close
    state = {
        "time": 1.5,
        "position": [0.3, 0.0, 0.4],
        "orientation": [1.0, 0.0, 0.0, 0.0],
        "linear_velocity": [0.0, 0.1, 0.0],
        "aperture": 0.08,
    }
    seen = Observation.of_state(state, belief={"predicted": 1})
    assert seen.time == 1.5 and seen.aperture == 0.08 and seen.belief == {"predicted": 1}
    np.testing.assert_array_equal(seen.linear_velocity, [0.0, 0.1, 0.0])
