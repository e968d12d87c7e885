"""A person guessing at a terminal (`assist guess`): each snippet plays on the robot (and in
the viewer's window with --gui; without one, it is sketched in the terminal), and the person
types the goal's number, or n for not sure; in a press-when-sure session they press Enter
once they are sure, while the motion plays, then type the goal.

Lines, not raw keys: the same loop runs at a terminal and from a pipe (the tests feed it).
"""

from __future__ import annotations

import os
import select
import threading
import time
from collections.abc import Callable

import zenoh

from clients.guesser import GuessingClient
from clients.sketch import label, sketch
from protocols import keys
from protocols.messages import STATE
from protocols.schema import ProtocolError

NOT_SURE = "n"
QUIT = "q"
PRESSED = (
    "The motion plays on the robot only: drawn here whole, it would",
    "give its end away before you press.",
)
WATCH = (
    "To watch the motion itself where there is a display:",
    "  assist view --user {user} --session {session}",
    "(or assist guess --gui); in a browser, assist ui (coming).",
)


class Quit(Exception):
    """The person asked to stop."""


def describe_scene(scene: dict) -> list[str]:
    """A line per object: its number (what to type), its name, where it is and its size."""
    lines = []
    for k, obj in enumerate(scene["objects"]):
        box = obj["box"]
        x, y, _ = box["center"]
        width = 2 * min(box["half_extents"][:2]) * 100
        lines.append(f"  {label(k)}  {box['name']:<12} at x {x:+.2f} y {y:+.2f} m, {width:.1f} cm")
    return lines


def motion_lines(scene: dict, snippet: dict, user: str, session: str) -> list[str]:
    """What the terminal shows of a snippet where no window shows the robot: its motion
    sketched; or, for a motion the person stops while it plays (press when sure: drawn
    whole, it would give its end away) or one with no path, what can be drawn and where to
    watch it."""
    if snippet["press"]:
        lines = [*sketch(scene), *PRESSED]
    else:
        lines = sketch(scene, snippet)
        if len(snippet["positions"]) > 1:
            return lines
    return lines + [line.format(user=user, session=session) for line in WATCH]


def parse_answer(text: str, goals: int) -> int | None:
    """A typed answer: the goal's index, or None for not sure; ValueError otherwise, and
    Quit for q."""
    answer = text.strip().lower()
    if answer == QUIT:
        raise Quit
    if answer == NOT_SURE:
        return None
    if answer.isdigit() and 1 <= int(answer) <= goals:
        return int(answer) - 1
    raise ValueError(f"type 1-{goals}, {NOT_SURE} (not sure) or {QUIT} (quit)")


class MotionClock:
    """Where the robot is in the snippet it plays: the time of its newest state in an
    episode begun after the snippet came (the robot resets its world for each)."""

    def __init__(self, zsession: zenoh.Session, user: str, session: str):
        self._lock = threading.Lock()
        self.episode, self.time, self.states = -1, 0.0, 0
        self._subscriber = zsession.declare_subscriber(
            keys.session_key(user, session, "state"), self._on_state
        )

    def _on_state(self, sample: zenoh.Sample) -> None:
        try:
            state = STATE.parse(sample.payload.to_bytes())
        except ProtocolError:
            return
        with self._lock:
            if state["episode"] >= self.episode:
                self.episode, self.time = state["episode"], state["time"]
                self.states += 1

    def now(self, since_episode: int) -> float | None:
        """The motion's time, if the robot plays a snippet newer than `since_episode`."""
        with self._lock:
            return self.time if self.episode > since_episode else None

    def close(self) -> None:
        self._subscriber.undeclare()


class Lines:
    """Lines from a file descriptor, with a timeout (a buffered text stream would read
    ahead, and `select` would not see what it holds)."""

    def __init__(self, fd: int):
        self.fd, self._buffer, self._ended = fd, b"", False

    def readline(self, timeout: float | None = None) -> str | None:
        """The next line ('' once the input ended), or None when none came in `timeout`."""
        deadline = None if timeout is None else time.monotonic() + timeout
        while b"\n" not in self._buffer and not self._ended:
            left = None if deadline is None else max(0.0, deadline - time.monotonic())
            if not select.select([self.fd], [], [], left)[0]:
                return None
            chunk = os.read(self.fd, 4096)
            self._buffer += chunk
            self._ended = not chunk
        line, newline, self._buffer = self._buffer.partition(b"\n")
        return (line + newline).decode(errors="replace")


def guess_session(
    client: GuessingClient,
    started: dict,
    source: Lines,
    say: Callable[[str], None],
    clock: MotionClock | None = None,
    draw: bool = False,
) -> dict | None:
    """Answer every snippet of a started session from `source`; the last reply (None when
    the person quit). `draw`: no window shows the robot, so each motion is sketched here
    (press when sure: the scene, once)."""
    goals = len(started["scene"]["objects"])
    snippet, reply = started["snippet"], None
    while True:
        since = clock.episode if clock is not None else -1
        arrived = time.monotonic()
        pressed_at = None
        total = started["queries"]
        done = reply["answered"] if reply else 0
        say(f"\nMotion {done + 1} of {total} ({snippet['stop_s']:.1f} s).")
        if draw and (reply is None or not snippet["press"]):
            for line in motion_lines(started["scene"], snippet, client.user, client.session):
                say(line)
        if snippet["press"]:
            say("Press Enter as soon as you are sure where it is going.")
            pressed = source.readline(timeout=snippet["stop_s"] + 0.5) is not None
            robot = clock.now(since) if clock is not None else None
            elapsed = robot if robot is not None else time.monotonic() - arrived
            pressed_at = min(max(elapsed, 0.0), snippet["stop_s"]) if pressed else snippet["stop_s"]
        goal = _ask_goal(source, say, goals)
        try:
            reply = client.guess(
                snippet["query"], goal=goal, not_sure=goal is None, pressed_at=pressed_at
            )
        except ProtocolError as error:
            say(f"refused: {error.message}")
            return None
        say(f"  stored as observer model v{reply['model_version']}")
        if reply["done"]:
            return reply
        snippet = reply["snippet"]


def _ask_goal(source: Lines, say: Callable[[str], None], goals: int) -> int | None:
    while True:
        say(f"Which object is it reaching for? [1-{goals}, {NOT_SURE} not sure, {QUIT} quit]")
        line = source.readline()
        if not line:
            raise Quit  # the input ended
        try:
            return parse_answer(line, goals)
        except ValueError as error:
            say(str(error))
