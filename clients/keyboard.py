"""Teleoperate the robot from the keyboard in a terminal, watching the robot's belief.

    assist drive --user alice --difficulty hard --arbitration aggressive

Keys toggle a motion on its axis: press once to start, again to stop; the opposite key
reverses it; x stops everything. (A terminal reports key presses but not releases, and
repeats only the last key held, so two held keys cannot be told apart from one: toggles let
w then a move diagonally. A held key's repeats are one press.)
    w/s  forward/back (x)     a/d  left/right (y)     r/f  up/down (z)
    j/l  turn (yaw)           i/k  tilt (pitch)       u/o  roll
    x  stop    space  close the gripper (ends the episode)    n  next episode    q  quit
The screen shows the goal the robot predicts and its confidence (and alpha: how much the
robot leads), and where each goal's nearest grasp is from the hand, in cm; `--bars` shows the
robot's belief in every goal as a bar instead (the sparse view is the default: a study found
the full distribution did not consistently help people). After each episode that ended at
a goal, the feedback (docs/protocol.md, feedback): when the robot knew the goal, P(goal)
over the motion as a strip, what misled it, and a tip. `assist drive --gui` also opens a
window on the scene. The real clock only: a person drives in real time.

The person is a Teleoperator (protocols/teleop.py) like any simulated user: the session
runner (clients/runner.py) asks `KeyboardUser.act` for each tick's input.
"""

from __future__ import annotations

import curses
import threading
import time

import numpy as np

from clients.runner import SessionRunner
from protocols.messages import DEMO, ERROR, FEEDBACK
from protocols.pacing import CycleTimer
from protocols.teleop import Observation, UserInput

LINEAR_SPEED = 0.10  # m/s on an axis
ANGULAR_SPEED = 0.6  # rad/s about an axis
REPEAT_GAP_S = 0.3  # a key seen again sooner than this is being held: its repeats are one press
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


SPEEDS = np.array([LINEAR_SPEED] * 3 + [ANGULAR_SPEED] * 3)
SPARKS = " ▁▂▃▄▅▆▇█"


def sparkline(values: list[float], marker_at: float | None = None) -> str:
    """Values in [0, 1] as one line of block characters; `marker_at` (a fraction of the
    line) is shown as a bar."""
    line = [SPARKS[min(len(SPARKS) - 1, round(v * (len(SPARKS) - 1)))] for v in values]
    if marker_at is not None and line:
        line[min(len(line) - 1, int(marker_at * len(line)))] = "|"
    return "".join(line)


def feedback_lines(report: dict) -> list[str]:
    """An episode's feedback as the screen shows it between episodes."""
    live = report["live"]
    best = report["best_settled_at"]
    record = f"your best so far {best:.0%}" if best is not None else "your first scored episode"
    lines = [
        f"the robot knew it was the {report['goal_name']} {live['settled_at']:.0%} into the "
        f"motion ({record})",
        f"P({report['goal_name']}) [{sparkline(report['strip']['p_true'], live['settled_at'])}]",
    ]
    if report["attribution"] is not None:
        lines.append(report["attribution"]["text"])
    return [*lines, f"tip: {report['tip']}"]


def toggle(axes: np.ndarray, key: str) -> None:
    """A movement key's press: its direction on its axis on, or off if it was on."""
    axis, sign = KEYS[key]
    axes[axis] = 0 if axes[axis] == sign else sign


def where(offset: np.ndarray) -> str:
    """An offset from the hand in the person's words: its length and the moves it takes
    (x forward, y left, z up), in cm."""
    words = (("fwd", "back"), ("left", "right"), ("up", "down"))
    parts = [
        f"{(ahead if v > 0 else behind)} {abs(v) * 100:.0f}"
        for v, (ahead, behind) in zip(offset, words, strict=True)
        if abs(v) >= 0.01
    ]
    return f"{np.linalg.norm(offset) * 100:4.0f} cm  {' '.join(parts) or 'here'}"


def belief_bars(
    posterior: list[float], names: list[str], predicted: int, width: int, offsets=None
) -> list[str]:
    """One line per goal: name, a bar as long as its probability, the number, and (given
    `offsets`) where the goal is from the hand."""
    lines = []
    label = max((len(n) for n in names), default=4)
    room = max(5, width - label - 14 - (34 if offsets is not None else 0))
    for i, (name, p) in enumerate(zip(names, posterior, strict=False)):
        mark = ">" if i == predicted else " "
        bar = "#" * round(p * room)
        line = f"{mark} {name:<{label}} {bar:<{room}} {p:5.2f}"
        lines.append(line if offsets is None else f"{line}  {where(offsets[i])}")
    return lines


class KeyboardUser:
    """The person at the keyboard, as a Teleoperator: each act() reads the keys pressed
    since the last tick; with every axis stopped, no input (the robot's deadman holds)."""

    def __init__(self, window, clock=time.monotonic):
        self.window = window
        self.clock = clock
        self.axes = np.zeros(6)  # -1, 0 or +1 on each of x, y, z, roll, pitch, yaw
        self.seen: dict[str, float] = {}  # when each movement key last came
        self.close_asked = self.next_asked = self.quit_asked = False

    def poll(self) -> None:
        while (code := self.window.getch()) != -1:
            key = chr(code).lower() if 0 <= code < 256 else ""
            now = self.clock()
            if key == "q":
                self.quit_asked = True
            elif key == "n":
                self.next_asked = True
            elif key == " ":
                self.close_asked = True
            elif key == "x":
                self.axes[:] = 0
            elif key in KEYS:
                held = now - self.seen.get(key, -1e9) < REPEAT_GAP_S
                self.seen[key] = now
                if not held:
                    toggle(self.axes, key)

    def act(self, seen: Observation) -> UserInput | None:
        self.poll()
        if self.close_asked:
            self.close_asked = False
            self.axes[:] = 0
            return UserInput.still(close=True)
        if not self.axes.any():
            return None
        twist = self.axes * SPEEDS
        return UserInput(twist[:3], twist[3:])


class Screen:
    """What the terminal shows: the session, the belief bars, the hand, the last outcome
    and error. Fed by the session's subscriptions."""

    def __init__(self, runner: SessionRunner, bars: bool = False):
        self.runner = runner
        self.bars = bars
        self.names = [o["box"]["name"] for o in runner.client.started["scene"]["objects"]]
        self.error = ""
        self.outcome = ""
        self.feedback: list[str] = []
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

    def on_feedback(self, payload: bytes) -> None:
        report = FEEDBACK.parse(payload)
        if report["episode"] == self.runner.episode:
            with self.lock:
                self.feedback = feedback_lines(report)

    def lines(self, width: int) -> list[str]:
        runner = self.runner
        state, belief = runner.state, runner.belief
        with self.lock:
            error, outcome, feedback = self.error, self.outcome, self.feedback
        client = runner.client
        lines = [f"user {client.user}  session {client.session}  episode {runner.episode}", ""]
        hand = np.array(state["position"])
        offsets = [self._nearest(k, hand) - hand for k in range(len(self.names))]
        if belief is not None:
            if self.bars:
                lines += belief_bars(
                    belief["posterior"], self.names, belief["predicted"], width, offsets
                )
            else:
                lines.append(f"the robot thinks: {self.names[belief['predicted']]}")
                lines += self._where_lines(offsets)
            lines.append("")
            lines.append(
                f"confidence {belief['confidence']:.2f}  alpha {belief['alpha']:.2f}  "
                f"{belief['status']}"
            )
        elif self.bars:
            uniform = [1.0 / len(self.names)] * len(self.names)
            lines += belief_bars(uniform, self.names, -1, width, offsets)
            lines.append("(move to see the robot's belief)")
        else:
            lines += self._where_lines(offsets)
            lines.append("(move to see what the robot predicts)")
        x, y, z = state["position"]
        lines.append(
            f"hand at ({x:+.3f}, {y:+.3f}, {z:+.3f}) m  "
            f"{'holding' if state['holding'] else 'moving'}"
        )
        keys = "w/s a/d r/f move  j/l i/k u/o turn (each toggles)  x stop  space close  n next  q"
        return [*lines, "", outcome, *feedback, error, "", keys]

    def _where_lines(self, offsets: list[np.ndarray]) -> list[str]:
        return [f"  {name:<16} {where(o)}" for name, o in zip(self.names, offsets, strict=True)]

    def _nearest(self, goal: int, hand: np.ndarray) -> np.ndarray:
        grasps = self.runner.client.started["scene"]["objects"][goal]["grasps"]
        positions = np.array([g["position"] for g in grasps])
        return positions[int(np.argmin(np.linalg.norm(positions - hand, axis=1)))]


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
            screen.feedback = []
