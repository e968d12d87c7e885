"""The robot playing a guessing session's snippets, for whoever watches: the legibility
service opens a world of the session on the robot service (the legibility scene of its
seed, on the real clock) and, for each snippet, resets the arm to its start and sends the
snippet's joints and gripper openings as joint commands at the control rate, in the
snippet's time. The robot publishes the arm's state on `<user>/<session>/state` as for any
session, so `assist view --user U --session S` (or any client of the state stream) shows
the motion; the robot holds the arm at the snippet's stop when the commands end. A new
snippet cuts the one playing short.

Playing is for people: a client answers from the snippet message alone, and a failed
robot (none running, a world it could not open) only means nothing moves there.
"""

from __future__ import annotations

import logging
import threading
import time

import numpy as np
import zenoh

from learners.motion.limits import Played
from protocols import keys
from protocols.messages import COMMAND, ROBOT_OPEN, ROBOT_OPENED, ROBOT_RESET, ROBOT_STATE, STATS
from protocols.pacing import CycleTimer
from protocols.schema import ProtocolError
from services.bus import query
from sim.panda import panda_limits

log = logging.getLogger("assist.legibility")
CONTROL_HZ = 100.0
OPEN_TIMEOUT_S = 20.0  # the robot checks every grasp of a new scene
OPEN_RETRY_S = 0.5
RESET_TIMEOUT_S = 5.0


class SnippetPlayer:
    """One guessing session's world on the robot, and the thread that plays its snippets."""

    def __init__(self, zsession: zenoh.Session, user: str, session: str, seed: int, owner: str):
        self.zenoh, self.user, self.session = zsession, user, session
        self.seed, self.owner = seed, owner
        self.played = 0  # snippets played to their stop
        self.failed: str | None = None  # why nothing plays, once the robot refused
        self._wanted: tuple[int, dict] | None = None  # (episode, snippet)
        self._episode = 0
        self._cond = threading.Condition()
        self._closed = False
        self._opened = False
        self._publisher = zsession.declare_publisher(
            keys.session_key(user, session, "command"), express=True
        )
        self._thread = threading.Thread(target=self._run, name="snippet-player", daemon=True)
        self._thread.start()

    def play(self, snippet: dict) -> None:
        """Play this snippet next (the one playing, if any, is cut short)."""
        with self._cond:
            self._episode += 1
            self._wanted = (self._episode, snippet)
            self._cond.notify_all()

    def stop(self) -> None:
        """Stop playing (the service is closing: the robot frees the world itself once the
        service's liveliness goes)."""
        with self._cond:
            self._closed = True
            self._cond.notify_all()

    def close(self) -> None:
        """Stop playing and close the session's world on the robot (it may take a while: a
        world still being opened is waited for)."""
        self.stop()
        self._thread.join(timeout=OPEN_TIMEOUT_S)
        self._publisher.undeclare()
        if self._opened:
            try:
                query(self.zenoh, self._key("close"), b"", STATS, RESET_TIMEOUT_S)
            except ProtocolError as error:
                log.info("user=%s session=%s world not closed: %s", self.user, self.session, error)

    def _key(self, verb: str) -> str:
        return keys.robot_key(self.user, self.session, verb)

    def _run(self) -> None:
        try:
            self._open()
        except ProtocolError as error:
            self.failed = str(error)
            log.warning(
                "user=%s session=%s snippets not played: %s", self.user, self.session, error
            )
            return
        while True:
            with self._cond:
                self._cond.wait_for(lambda: self._closed or self._wanted is not None)
                if self._closed:
                    return
                (episode, snippet), self._wanted = self._wanted, None
            try:
                self._play(episode, snippet)
            except ProtocolError as error:
                log.warning(
                    "user=%s session=%s snippet not played: %s", self.user, self.session, error
                )

    def _open(self) -> None:
        """Open the session's world, asking again while no robot answers (one starting,
        or not yet known to this process's Zenoh session) until OPEN_TIMEOUT_S."""
        request = ROBOT_OPEN.dump(
            seed=self.seed, difficulty="legibility", clock="real", min_goals=1, owner=self.owner
        )
        deadline = time.monotonic() + OPEN_TIMEOUT_S
        while True:
            try:
                query(self.zenoh, self._key("open"), request, ROBOT_OPENED, OPEN_TIMEOUT_S)
                self._opened = True
                return
            except ProtocolError as error:
                with self._cond:
                    closed = self._closed
                if error.code != "unavailable" or closed or time.monotonic() > deadline:
                    raise
            time.sleep(OPEN_RETRY_S)

    def _play(self, episode: int, snippet: dict) -> None:
        """Back to the start, then the snippet's joints in its time (until a newer one)."""
        reset = ROBOT_RESET.dump(episode=episode)
        query(self.zenoh, self._key("reset"), reset, ROBOT_STATE, RESET_TIMEOUT_S)
        times = np.asarray(snippet["times"], dtype=float)
        joints = Played(times, np.asarray(snippet["joints"], dtype=float), panda_limits())
        aperture = np.asarray(snippet["aperture"], dtype=float)
        timer, started, tick = CycleTimer(1.0 / CONTROL_HZ), time.monotonic(), 0
        while (now := time.monotonic() - started) <= times[-1]:
            with self._cond:
                if self._closed or self._wanted is not None:
                    return
            target = joints(now)
            self._publisher.put(
                COMMAND.dump(
                    episode=episode,
                    tick=tick,
                    joints=target.tolist(),
                    aperture=float(np.interp(now, times, aperture)),
                )
            )
            tick += 1
            timer.wait()
        self.played += 1
