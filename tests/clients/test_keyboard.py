"""The keyboard client: toggled axes (a terminal gives presses, not releases), belief bars
with where each goal is from the hand."""

from __future__ import annotations

import numpy as np

from clients.keyboard import ANGULAR_SPEED, LINEAR_SPEED, KeyboardUser, belief_bars, where
from protocols.teleop import Observation

SEEN = Observation(0.0, np.zeros(3), np.array([0.0, 0.0, 0.0, 1.0]), np.zeros(3))


class Keys:
    """A terminal that delivers scripted key presses, each at its own time."""

    def __init__(self):
        self.queue: list[tuple[float, int]] = []
        self.now = 0.0  # when the next press comes
        self.clock = 0.0  # when the key being read came

    def press(self, keys: str, every: float = 0.5) -> None:
        for key in keys:
            self.queue.append((self.now, ord(key)))
            self.now += every

    def getch(self) -> int:
        if not self.queue:
            return -1
        self.clock, code = self.queue.pop(0)
        return code


def user_on(keys: Keys) -> KeyboardUser:
    return KeyboardUser(keys, clock=lambda: keys.clock)


def test_keys_toggle_their_axis_so_two_axes_move_at_once():
    keys = Keys()
    person = user_on(keys)
    assert person.act(SEEN) is None  # nothing pressed: hands off, the deadman holds
    keys.press("wa")
    command = person.act(SEEN)
    np.testing.assert_allclose(command.linear, [LINEAR_SPEED, LINEAR_SPEED, 0.0])
    keys.press("d")  # the opposite key reverses its axis
    np.testing.assert_allclose(person.act(SEEN).linear, [LINEAR_SPEED, -LINEAR_SPEED, 0.0])
    keys.press("wj")  # w again stops x; j turns about z
    command = person.act(SEEN)
    np.testing.assert_allclose(command.linear, [0.0, -LINEAR_SPEED, 0.0])
    np.testing.assert_allclose(command.angular, [0.0, 0.0, ANGULAR_SPEED])
    keys.press("x")
    assert person.act(SEEN) is None


def test_a_held_key_s_repeats_are_one_press():
    keys = Keys()
    person = user_on(keys)
    keys.press("wwwwwwww", every=0.03)  # the terminal's auto-repeat while w is held
    np.testing.assert_allclose(person.act(SEEN).linear, [LINEAR_SPEED, 0.0, 0.0])
    keys.now += 0.5
    keys.press("w")  # released, then pressed again: stop
    assert person.act(SEEN) is None


def test_space_closes_and_stops_and_the_session_keys_are_noted():
    keys = Keys()
    person = user_on(keys)
    keys.press("w ")
    assert person.act(SEEN).close
    assert person.act(SEEN) is None
    keys.press("nq")
    person.poll()
    assert person.next_asked and person.quit_asked


def test_belief_bars_mark_the_prediction_scale_with_probability_and_say_where():
    lines = belief_bars([0.7, 0.2, 0.1], ["mug", "box", "can"], predicted=0, width=40)
    assert lines[0].startswith(">") and not lines[1].startswith(">")
    assert lines[0].count("#") > lines[1].count("#") > lines[2].count("#")
    assert lines[0].endswith("0.70")
    offsets = [np.array([0.12, 0.05, -0.2]), np.array([0.0, -0.3, 0.0]), np.zeros(3)]
    lines = belief_bars([0.7, 0.2, 0.1], ["mug", "box", "can"], 0, 100, offsets)
    assert lines[0].endswith("fwd 12 left 5 down 20") and lines[1].endswith("right 30")
    assert where(np.zeros(3)).endswith("here")


def _screen(bars: bool):
    """A Screen on a stand-in runner: a session's started reply, state and belief."""
    from types import SimpleNamespace

    from clients.keyboard import Screen

    objects = [
        {"box": {"name": name}, "grasps": [{"position": [0.5, y, 0.1]}]}
        for name, y in (("mug", 0.2), ("box", -0.2))
    ]
    client = SimpleNamespace(user="ann", session="s1", started={"scene": {"objects": objects}})
    state = {"position": [0.3, 0.0, 0.3], "holding": False}
    belief = {
        "posterior": [0.8, 0.2],
        "predicted": 0,
        "confidence": 0.8,
        "alpha": 0.3,
        "status": "assisting",
    }
    runner = SimpleNamespace(client=client, state=state, belief=belief, episode=2)
    return Screen(runner, bars=bars)


def test_the_screen_shows_the_prediction_by_default_and_bars_on_request():
    sparse, full = _screen(False).lines(100), _screen(True).lines(100)
    assert "the robot thinks: mug" in sparse and not any("#" in line for line in sparse)
    assert "confidence 0.80  alpha 0.30  assisting" in sparse
    assert any(line.startswith(">") and "#" in line for line in full)


def test_the_screen_shows_an_episodes_feedback():
    from protocols.messages import FEEDBACK

    screen = _screen(False)
    report = {
        "user": "ann",
        "session": "s1",
        "episode": 2,
        "demo_id": "d",
        "goal": 1,
        "goal_name": "box",
        "duration_s": 4.0,
        "strip": {"times": [0.0, 2.0, 4.0], "p_true": [0.1, 0.5, 1.0]},
        "live": {"settled_at": 0.5, "legibility": 0.4, "confidently_wrong": 0.2, "right": 0.5},
        "reference": {"settled_at": 0.5, "legibility": 0.4, "confidently_wrong": 0.2, "right": 0.5},
        "attribution": None,
        "best_settled_at": 0.3,
        "trend": None,
        "episodes_scored": 4,
        "tip_kind": "late",
        "tip": "move toward the box on a diagonal",
        "created_at": "now",
    }
    screen.on_feedback(FEEDBACK.dump(**report))
    shown = "\n".join(screen.lines(100))
    assert "the robot knew it was the box 50% into the motion (your best so far 30%)" in shown
    assert "[▁|█]" in shown and "tip: move toward the box on a diagonal" in shown
    screen.on_feedback(FEEDBACK.dump(**{**report, "episode": 1, "tip": "stale"}))
    assert "stale" not in "\n".join(screen.lines(100))  # a late report of an earlier episode
