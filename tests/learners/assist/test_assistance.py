"""The assistance tick, written once, and the demo recorder beside it."""

from __future__ import annotations

import numpy as np
import pytest

from learners.assist.arbitration import ARBITRATION_MODES, arbitration_from_spec, blend
from learners.assist.assistance import Assistant, Recording, StraightLineP
from learners.base.geometry import hand_orientation
from learners.base.goals import Goal, GoalSet, Grasp
from learners.intent.prediction import GoalPredictor

DOWN = np.array([0.0, 0.0, -1.0])
HAND = hand_orientation(DOWN, np.array([0.0, -1.0, 0.0]))


def goal_set() -> GoalSet:
    grasp = lambda x, y: Grasp(np.array([x, y, 0.05]), HAND, DOWN)  # noqa: E731
    return GoalSet([Goal("left", (grasp(0.5, 0.2),)), Goal("right", (grasp(0.5, -0.2),))])


class CountingP:
    """A P that says where it was asked to go, and from which joints."""

    def __init__(self):
        self.calls, self.resets = [], 0

    def __call__(self, goal, position, orientation, joints):
        self.calls.append((goal, joints))
        return np.array([0.0, 0.1 if goal == 0 else -0.1, 0.0, 0.0, 0.0, 0.0])

    def reset(self):
        self.resets += 1

    def close(self):
        pass

    def counters(self):
        return {"asked": len(self.calls)}


def test_a_step_is_posterior_then_confidence_then_alpha_then_p_then_blend():
    goals = goal_set()
    p = CountingP()
    assistant = Assistant(GoalPredictor(goals), ARBITRATION_MODES["aggressive"], p)
    reference = GoalPredictor(goals)
    position, user = np.array([0.3, 0.0, 0.3]), np.array([0.1, 0.08, -0.05, 0, 0, 0])
    joints = np.arange(7.0)
    for _ in range(40):
        step = assistant.step(position, HAND, user, 0.01, joints)
        posterior = reference.update(position, HAND, user[:3], user[3:], 0.01)
        confidence = ARBITRATION_MODES["aggressive"].confidence_of(posterior)
        alpha = ARBITRATION_MODES["aggressive"].alpha(confidence)
        np.testing.assert_array_equal(step.posterior, posterior)
        assert (step.predicted, step.confidence, step.alpha) == (0, confidence, alpha)
        if alpha > 0:
            expected = blend(user, p(0, position, HAND, joints), alpha)
            p.calls.pop()
            np.testing.assert_array_equal(step.twist, expected)
        position = position + 0.01 * user[:3]
    assert step.alpha > 0 and p.calls and p.calls[-1] == (0, joints)


def test_without_confidence_p_is_not_asked_and_the_command_is_the_user_s():
    p = CountingP()
    assistant = Assistant(GoalPredictor(goal_set()), ARBITRATION_MODES["none"], p)
    user = np.array([0.1, 0.1, 0.0, 0.0, 0.0, 0.2])
    step = assistant.step(np.array([0.3, 0.0, 0.3]), HAND, user, 0.01)
    np.testing.assert_array_equal(step.twist, user)
    assert step.alpha == 0 and not p.calls
    assistant.reset()
    assert p.resets == 1 and np.allclose(assistant.predictor.posterior, 0.5)


def test_the_straight_line_p_heads_for_the_goal_s_nearest_grasp():
    p = StraightLineP(goal_set())
    twist = p(1, np.array([0.3, 0.0, 0.3]), HAND, None)
    assert twist[1] < 0 and twist[0] > 0 and p.counters() == {}
    a = Assistant(GoalPredictor(goal_set()), arbitration_from_spec("ramp:0.0:0.5:1.0"), p)
    assert a.goal_at(np.array([0.5, 0.2, 0.05]), HAND) == 0
    assert a.goal_at(np.array([0.5, 0.0, 0.05]), HAND) is None


def test_the_recording_keeps_every_tick_as_columns_and_as_the_wire_s_rows():
    assistant = Assistant(GoalPredictor(goal_set()), ARBITRATION_MODES["timid"], CountingP())
    recording = Recording(2)
    position, user = np.array([0.3, 0.0, 0.3]), np.array([0.05, 0.1, 0.0, 0.0, 0.0, 0.1])
    for k in range(5):
        step = assistant.step(position, HAND, user, 0.01)
        recording.add(0.01 * k, position, HAND, user, step, np.full(7, 0.1 * k), 0.04)
    arrays, rows = recording.arrays(), recording.message()
    assert arrays["joints"].shape == (5, 7) and arrays["joints"][3, 0] == pytest.approx(0.3)
    assert rows["aperture"] == [0.04] * 5
    assert recording.ticks == 5
    assert arrays["posterior"].shape == (5, 2) and arrays["time"].shape == (5,)
    assert rows["position"][4] == position.tolist() and len(rows["alpha"]) == 5
    np.testing.assert_array_equal(arrays["command_twist"][-1], step.twist)
    assert Recording(3).arrays()["posterior"].shape == (0, 3)


def test_bad_input_to_a_step_is_refused():
    assistant = Assistant(GoalPredictor(goal_set()), ARBITRATION_MODES["timid"], CountingP())
    with pytest.raises(ValueError, match="finite"):
        assistant.step(np.array([0.3, 0.0, np.nan]), HAND, np.zeros(6), 0.01)
    with pytest.raises(ValueError, match="dt"):
        assistant.step(np.array([0.3, 0.0, 0.3]), HAND, np.zeros(6), 0.0)
