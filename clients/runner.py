"""Drive any user (protocols/teleop.py Teleoperator) through a session of the services.

On the simulated clock each state is answered with the input for its tick, and the robot
runs the next tick as soon as the command arrives: a lockstep as fast as the services go,
and the same episode as in process, tick for tick. On the real clock the user acts at the
control rate on the newest state seen, as a person does.
"""

from __future__ import annotations

import dataclasses
import threading
import time
from collections.abc import Callable

import zenoh

from clients.session import SessionClient
from protocols.messages import BELIEF, STATE, SessionOptions
from protocols.pacing import CycleTimer
from protocols.schema import ProtocolError
from protocols.teleop import Observation, Teleoperator, UserInput

STALL_S = 20.0  # simulated clock: no state for this long, the session is stuck; say so


@dataclasses.dataclass
class Played:
    """How an episode went from the user's side."""

    closed: bool  # the user closed the gripper
    inputs: int  # inputs sent, the closing one left out


class SessionRunner:
    """A user's session: the client, the newest state (and belief, with `show_belief`), and
    episodes played one at a time. `subscriptions` adds callbacks for other topics (demo,
    error), declared before the session starts, as every subscription is."""

    def __init__(
        self,
        zsession: zenoh.Session,
        user: str,
        options: SessionOptions,
        subscriptions: dict | None = None,
        show_belief: bool = False,
    ):
        self.options = options
        self.episode = 0
        self.belief: dict | None = None
        self.state: dict | None = None
        self.last_error = ""
        self._answer: Callable[[dict], None] | None = None
        topics = {"state": self._on_state, **(subscriptions or {})}
        if show_belief:
            topics["belief"] = self._on_belief
        self.client = SessionClient.start(zsession, user, options, topics)
        if self.state is None:
            self.state = self.client.started["state"]
        self.dt = 1.0 / self.client.started["control_hz"]

    def _on_state(self, payload: bytes) -> None:
        try:
            state = STATE.parse(payload)
        except ProtocolError as error:
            self.last_error = f"a bad state: {error}"
            return
        if state["episode"] < self.episode:
            return  # a late state of an episode already over
        self.state = state
        answer = self._answer
        if answer is not None:
            answer(state)

    def _on_belief(self, payload: bytes) -> None:
        try:
            self.belief = BELIEF.parse(payload)
        except ProtocolError as error:
            self.last_error = f"a bad belief: {error}"

    def next_episode(self, arbitration: str | None = None, trial: dict | None = None) -> None:
        reply = self.client.next_episode(arbitration, trial)
        self.episode, self.state, self.belief = reply["episode"], reply["state"], None

    def seen(self) -> Observation:
        return Observation.of_state(self.state, self.belief)

    def play(self, user: Teleoperator, max_ticks: int, **real_clock) -> Played:
        """One episode of `user`, to its close or `max_ticks`. On the real clock,
        `on_tick()` runs every tick and `stop()` ends the episode early."""
        if self.options.clock == "sim":
            return self._lockstep(user, max_ticks)
        return self._paced(user, max_ticks, **real_clock)

    def _lockstep(self, user: Teleoperator, max_ticks: int) -> Played:
        episode, done = self.episode, threading.Event()
        played = Played(False, 0)
        progress = [time.monotonic()]

        def answer(state: dict) -> None:
            if state["episode"] != episode or done.is_set():
                return
            progress[0] = time.monotonic()
            if state["tick"] >= max_ticks:
                done.set()
                return
            command = user.act(Observation.of_state(state)) or UserInput.still()
            played.closed = command.close
            played.inputs += not command.close
            self.client.send(command, tick=state["tick"])
            if command.close:
                done.set()

        self._answer = answer
        try:
            answer(self.state)
            while not done.wait(0.5):
                if time.monotonic() - progress[0] > STALL_S:
                    where = f"{self.client.user}/{self.client.session}"
                    last = self.last_error or "no error reported"
                    tick = self.state["tick"]
                    raise ProtocolError("unavailable", f"session {where} stalled at {tick}: {last}")
        finally:
            self._answer = None
        return played

    def _paced(self, user: Teleoperator, max_ticks: int, on_tick=None, stop=None) -> Played:
        played = Played(False, 0)
        timer = CycleTimer(self.dt)
        for _ in range(max_ticks):
            timer.wait()
            command = user.act(self.seen())
            if on_tick is not None:
                on_tick()
            if stop is not None and stop():
                break
            if command is None:
                continue
            self.client.send(command, sent_ns=time.time_ns())
            if command.close:
                played.closed = True
                break
            played.inputs += 1
        return played

    def end(self) -> None:
        try:
            self.client.end()
        finally:
            self.client.close()
