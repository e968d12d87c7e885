"""Teleoperate the robot from the keyboard in a terminal, watching the robot's belief.

    assist drive --user alice --difficulty hard --arbitration aggressive

Keys (hold them: the terminal's key repeat keeps an axis moving):
    w/s  forward/back (x)     a/d  left/right (y)     r/f  up/down (z)
    j/l  turn (yaw)           i/k  tilt (pitch)       u/o  roll
    space  close the gripper (ends the episode)       n  next episode      q  quit
The bars show the posterior of each goal, the predicted one marked, with the confidence
and alpha (how much the robot leads). The real clock only: a person drives in real time.
"""

from __future__ import annotations

import curses
import threading
import time

import numpy as np

from protocols.messages import BELIEF, ERROR, STATE
from protocols.schema import ProtocolError

LINEAR_SPEED = 0.10  # m/s per held key
ANGULAR_SPEED = 0.6  # rad/s per held key
HOLD_S = 0.15  # a key counts as held this long after its last repeat
RATE_HZ = 100.0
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


class Driver:
    """The terminal UI's state, fed by the session's subscribers."""

    def __init__(self, client):
        self.client = client
        self.names = [o["box"]["name"] for o in client.started["scene"]["objects"]]
        self.state = client.started["state"]
        self.belief: dict | None = None
        self.error = ""
        self.demo_outcome = ""
        self.lock = threading.Lock()

    def on_state(self, payload: bytes) -> None:
        try:
            state = STATE.parse(payload)
        except ProtocolError:
            return
        with self.lock:
            self.state = state

    def on_belief(self, payload: bytes) -> None:
        try:
            belief = BELIEF.parse(payload)
        except ProtocolError:
            return
        with self.lock:
            self.belief = belief

    def on_error(self, payload: bytes) -> None:
        error = ERROR.parse(payload)
        with self.lock:
            self.error = f"{error['service']}: {error['code']}: {error['message']}"

    def on_demo(self, payload: bytes) -> None:
        from protocols.messages import DEMO

        demo = DEMO.parse(payload)
        goal = demo["at_goal"]
        took = self.names[goal] if goal is not None else "nothing"
        with self.lock:
            self.demo_outcome = (
                f"episode {demo['episode']}: {demo['outcome']}, took {took}, "
                f"{demo['ticks'] * demo['dt']:.1f} s - press n for the next one"
            )

    def screen(self, width: int) -> list[str]:
        with self.lock:
            state, belief, error, outcome = self.state, self.belief, self.error, self.demo_outcome
        head = f"user {self.client.user}  session {self.client.session}  "
        head += f"episode {self.client.episode}"
        lines = [head, ""]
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
        lines += [
            "",
            outcome,
            error,
            "",
            "w/s a/d r/f move  j/l i/k u/o turn  space close  n next  q quit",
        ]
        return lines


def run(client) -> None:
    """The curses loop: keys in, inputs out at 100 Hz, the screen redrawn at 20 Hz."""
    driver = Driver(client)
    client.subscribe("state", driver.on_state)
    client.subscribe("belief", driver.on_belief)
    client.subscribe("error", driver.on_error)
    client.subscribe("demo", driver.on_demo)
    curses.wrapper(_loop, client, driver)


def _loop(window, client, driver: Driver) -> None:
    curses.curs_set(0)
    window.nodelay(True)
    pressed: dict[str, float] = {}
    period = 1.0 / RATE_HZ
    next_tick = time.monotonic()
    frame = 0
    over = False
    while True:
        now = time.monotonic()
        while (code := window.getch()) != -1:
            key = chr(code).lower() if 0 <= code < 256 else ""
            if key == "q":
                return
            if key == " " and not over:
                client.send((0.0, 0.0, 0.0), close=True)
                over = True
            elif key == "n":
                client.next_episode()
                over, driver.demo_outcome, driver.error = False, "", ""
            elif key in KEYS:
                pressed[key] = now
        held = {k for k, t in pressed.items() if now - t < HOLD_S}
        if held and not over:
            linear, angular = twist_from_keys(held)
            client.send(linear, angular, sent_ns=time.time_ns())
        if frame % 5 == 0:
            height, width = window.getmaxyx()
            window.erase()
            for row, line in enumerate(driver.screen(width)[: height - 1]):
                window.addnstr(row, 0, line, width - 1)
            window.refresh()
        frame += 1
        next_tick += period
        time.sleep(max(0.0, next_tick - time.monotonic()))
