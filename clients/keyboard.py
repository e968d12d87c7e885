"""Teleoperate the robot from the keyboard in a terminal, watching the robot's belief.

    assist drive --user alice --difficulty hard --arbitration aggressive

Keys (hold them: the terminal's key repeat keeps an axis moving):
    w/s  forward/back (x)     a/d  left/right (y)     r/f  up/down (z)
    j/l  turn (yaw)           i/k  tilt (pitch)       u/o  roll
    space  close the gripper (ends the episode)       n  next episode      q  quit
The bars show the posterior of each goal, the predicted one marked, with the confidence
and alpha (how much the robot leads). The real clock only: a person drives in real time.

The person is a Teleoperator (protocols/teleop.py) like any simulated user: the session
runner (clients/runner.py) asks `KeyboardUser.act` for each tick's input.
"""

from __future__ import annotations

import curses
import threading
import time

import numpy as np

from clients.runner import SessionRunner
from protocols.messages import DEMO, ERROR
from protocols.pacing import CycleTimer
from protocols.teleop import Observation, UserInput

LINEAR_SPEED = 0.10  # m/s per held key
ANGULAR_SPEED = 0.6  # rad/s per held key
HOLD_S = 0.15  # a key counts as held this long after its last repeat
SCREEN_HZ = 20.0
NO_LIMIT = 10**9  # ticks: a person's episode lasts until they end it
KEYS = {
    "w": (0, +1),
    "s": (0, -1),
    "a": (1, +1),
    "d": (1, -1),
    "r": (2, +1),
    "f": (2, -1),
    "u": (3, +1),
    "o": (3, -1),
    "i": (4, +1),
    "k": (4, -1),
    "j": (5, +1),
    "l": (5, -1),
}


def twist_from_keys(held: set[str]) -> tuple[list[float], list[float]]:
    """The twist the held keys ask for (opposite keys cancel)."""
    twist = np.zeros(6)
    for key in held:
        if key in KEYS:
            axis, sign = KEYS[key]
            twist[axis] += sign * (LINEAR_SPEED if axis < 3 else ANGULAR_SPEED)
    return twist[:3].tolist(), twist[3:].tolist()


def belief_bars(posterior: list[float], names: list[str], predicted: int, width: int) -> list[str]:
    """One line per goal: name, a bar as long as its probability, the number."""
    lines = []
    label = max((len(n) for n in names), default=4)
    room = max(5, width - label - 14)
    for i, (name, p) in enumerate(zip(names, posterior, strict=False)):
        mark = ">" if i == predicted else " "
        bar = "#" * round(p * room)
        lines.append(f"{mark} {name:<{label}} {bar:<{room}} {p:5.2f}")
    return lines


class KeyboardUser:
    """The person at the keyboard, as a Teleoperator: each act() reads the keys pressed
    since the last tick; with no movement key held, no input (the robot's deadman holds)."""

    def __init__(self, window):
        self.window = window
        self.pressed: dict[str, float] = {}
        self.close_asked = self.next_asked = self.quit_asked = False

    def poll(self) -> None:
        now = time.monotonic()
        while (code := self.window.getch()) != -1:
            key = chr(code).lower() if 0 <= code < 256 else ""
            if key == "q":
                self.quit_asked = True
            elif key == "n":
                self.next_asked = True
            elif key == " ":
                self.close_asked = True
            elif key in KEYS:
                self.pressed[key] = now

    def act(self, seen: Observation) -> UserInput | None:
        self.poll()
        if self.close_asked:
            self.close_asked = False
            return UserInput.still(close=True)
        now = time.monotonic()
        held = {k for k, t in self.pressed.items() if now - t < HOLD_S}
        if not held:
            return None
        linear, angular = twist_from_keys(held)
        return UserInput(np.array(linear), np.array(angular))


class Screen:
    """What the terminal shows: the session, the belief bars, the hand, the last outcome
    and error. Fed by the session's subscriptions."""

    def __init__(self, runner: SessionRunner):
        self.runner = runner
        self.names = [o["box"]["name"] for o in runner.client.started["scene"]["objects"]]
        self.error = ""
        self.outcome = ""
        self.lock = threading.Lock()

    def on_error(self, payload: bytes) -> None:
        error = ERROR.parse(payload)
        with self.lock:
            self.error = f"{error['service']}: {error['code']}: {error['message']}"

    def on_demo(self, payload: bytes) -> None:
        demo = DEMO.parse(payload)
        goal = demo["at_goal"]
        took = self.names[goal] if goal is not None else "nothing"
        with self.lock:
            self.outcome = (
                f"episode {demo['episode']}: {demo['outcome']}, took {took}, "
                f"{demo['ticks'] * demo['dt']:.1f} s - press n for the next one"
            )

    def lines(self, width: int) -> list[str]:
        runner = self.runner
        state, belief = runner.state, runner.belief
        with self.lock:
            error, outcome = self.error, self.outcome
        client = runner.client
        lines = [f"user {client.user}  session {client.session}  episode {runner.episode}", ""]
        if belief is not None:
            lines += belief_bars(belief["posterior"], self.names, belief["predicted"], width)
            lines.append("")
            lines.append(
                f"confidence {belief['confidence']:.2f}  alpha {belief['alpha']:.2f}  "
                f"{belief['status']}"
            )
        else:
            lines.append("(move to see the robot's belief)")
        x, y, z = state["position"]
        lines.append(
            f"hand at ({x:+.3f}, {y:+.3f}, {z:+.3f}) m  "
            f"{'holding' if state['holding'] else 'moving'}"
        )
        keys = "w/s a/d r/f move  j/l i/k u/o turn  space close  n next  q quit"
        return [*lines, "", outcome, error, "", keys]


def drive(runner: SessionRunner, screen: Screen) -> None:
    """The curses loop: inputs at the control rate, the screen redrawn at 20 Hz."""
    curses.wrapper(_loop, runner, screen)


def _draw(window, screen: Screen) -> None:
    height, width = window.getmaxyx()
    window.erase()
    for row, line in enumerate(screen.lines(width)[: height - 1]):
        window.addnstr(row, 0, line, width - 1)
    window.refresh()


def _loop(window, runner: SessionRunner, screen: Screen) -> None:
    curses.curs_set(0)
    window.nodelay(True)
    person = KeyboardUser(window)
    frame = [0]

    def on_tick() -> None:
        frame[0] += 1
        if frame[0] % round(1.0 / (runner.dt * SCREEN_HZ)) == 0:
            _draw(window, screen)

    def asked() -> bool:
        return person.quit_asked or person.next_asked

    while not person.quit_asked:
        runner.play(person, NO_LIMIT, on_tick=on_tick, stop=asked)
        timer = CycleTimer(1.0 / SCREEN_HZ)
        while not asked():  # the episode is over: wait for n or q
            timer.wait()
            person.poll()
            _draw(window, screen)
        if person.next_asked and not person.quit_asked:
            runner.next_episode()
            person.next_asked = False
            screen.outcome = screen.error = ""
