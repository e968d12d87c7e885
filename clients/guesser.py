"""A client of the legibility service: start a guessing session, answer each snippet, get
the next; and a simulated observer (sim/observers.py) answering as such a client does.

    client = GuessingClient(zsession, "alice")
    started = client.start(seed=0, queries=30)
    reply = client.guess(started["snippet"]["query"], goal=1)    # or not_sure=True

A "press when sure" session (`start(press=True)`) shows whole motions, and each answer says
when the user stopped the motion: `guess(query, goal=1, pressed_at=0.8)`.
"""

from __future__ import annotations

import secrets
import time

import numpy as np
import zenoh

from clients.session import wait_for_services
from learners.base.scene import Scene
from learners.legibility.observer import Layout, Snippet, layout_of
from learners.legibility.queries import checkpoints
from protocols import keys
from protocols.messages import (
    GUESS,
    GUESS_REPLY,
    GUESSING_START,
    GUESSING_STARTED,
    GUESSING_STOP,
    GUESSING_STOPPED,
)
from services.bus import query
from sim.observers import SimulatedObserver
from sim.outside_observers import OutsideObserver

START_TIMEOUT_S = 180.0  # a new scene's query pool takes ~20 s to build on 2 quiet cores,
# several times that on a busy host: the first guess of a scene waits for it


class GuessingClient:
    """One guessing session of one user."""

    def __init__(self, zsession: zenoh.Session, user: str, name: str | None = None):
        self.zenoh = zsession
        self.user = keys.check_name("user", user)
        self.session = keys.check_name("session", secrets.token_hex(16) if name is None else name)

    def start(
        self,
        seed: int = 0,
        queries: int = 30,
        mode: str = "active",
        sure: float = 0.0,
        press: bool = False,
        play: bool = True,
        probe: dict | None = None,
    ):
        """The scene, the model version resumed from, and the first snippet; `play`: the
        robot plays each snippet in a world of this session (its `state`), for a viewer;
        `probe` ({motion, goal}): one held-out motion instead of queries."""
        more = {} if probe is None else {"probe": probe}
        body = GUESSING_START.dump(
            seed=seed, queries=queries, mode=mode, sure=sure, press=press, play=play, **more
        )
        wait_for_services(self.zenoh, START_TIMEOUT_S, names=("legibility",))
        return query(
            self.zenoh,
            keys.session_key(self.user, self.session, "guessing"),
            body,
            GUESSING_STARTED,
            timeout=START_TIMEOUT_S,
        )

    def stop(self) -> dict:
        """End the session early: what was answered is kept, the robot's world closed."""
        return query(
            self.zenoh,
            keys.session_key(self.user, self.session, "stop"),
            GUESSING_STOP.dump(),
            GUESSING_STOPPED,
        )

    def guess(
        self,
        query_id: int,
        goal: int | None = None,
        not_sure: bool = False,
        confidence: float = 1.0,
        pressed_at: float | None = None,
    ) -> dict:
        body = {"query": query_id, "confidence": confidence, "not_sure": not_sure}
        if goal is not None:
            body["goal"] = goal
        if pressed_at is not None:
            body["pressed_at"] = pressed_at
        return query(
            self.zenoh,
            keys.session_key(self.user, self.session, "guess"),
            GUESS.dump(**body),
            GUESS_REPLY,
        )


def snippet_of(message: dict) -> Snippet:
    """A snippet message as the observer model reads it."""
    return Snippet(
        np.array(message["times"]),
        np.array(message["positions"]),
        np.array(message["approach"]),
        np.array(message["aperture"]),
    )


def simulated_answer(
    observer: SimulatedObserver | OutsideObserver,
    layout: Layout,
    snippet: dict,
    rng: np.random.Generator,
) -> tuple[int | None, bool, float | None]:
    """What a simulated observer answers to a snippet: (goal, not sure, pressed at). Seen
    up to its stop; or, press when sure, watched to each checkpoint in turn (as the model
    reads a press, learners/legibility/queries.py) and stopped at the first one it is sure at."""
    seen = snippet_of(snippet)
    answers = observer.distributions(layout, seen)  # (K, G + 1) had it stopped at each
    goals = len(layout.goals)
    if not snippet.get("press"):
        answer = int(rng.choice(goals + 1, p=answers[-1]))
        return (None, True, None) if answer == goals else (answer, False, None)
    for k in checkpoints(len(seen.times)):
        answer = int(rng.choice(goals + 1, p=answers[k]))
        if answer != goals:
            return answer, False, float(seen.times[k])
    return None, True, float(seen.times[-1])


def run_simulated_guesser(
    client: GuessingClient,
    observer: SimulatedObserver,
    seed: int,
    queries: int,
    rng: np.random.Generator,
    press: bool = False,
    play: bool = False,
    watch: bool = False,
) -> dict:
    """A whole guessing session answered by a simulated observer (from the snippet
    messages: the robot plays them only with `play`, for someone watching); the round trip
    from each guess to the next snippet (ms), and the last reply. With `watch`, each answer
    waits until the snippet has played at its real speed (its `stop_s`, or for a press the
    time pressed), as on a participant's page, and is sent the moment it has."""
    started = client.start(seed=seed, queries=queries, press=press, play=play)
    layout = layout_of(Scene.from_dict(started["scene"]))
    snippet, reply, roundtrips = started["snippet"], None, []
    shown = time.perf_counter()
    while True:
        goal, not_sure, pressed_at = simulated_answer(observer, layout, snippet, rng)
        if watch:
            played = snippet["stop_s"] if pressed_at is None else pressed_at
            time.sleep(max(0.0, shown + played - time.perf_counter()))
        sent = time.perf_counter()
        reply = client.guess(snippet["query"], goal=goal, not_sure=not_sure, pressed_at=pressed_at)
        roundtrips.append((time.perf_counter() - sent) * 1e3)
        if reply["done"]:
            return {"started": started, "last": reply, "roundtrip_ms": roundtrips}
        snippet = reply["snippet"]
        shown = time.perf_counter()
