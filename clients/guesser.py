"""A client of the legibility service: start a guessing session, answer each snippet, get
the next; and a simulated observer (sim/observers.py) answering as such a client does.

    client = GuessingClient(zsession, "alice")
    started = client.start(seed=0, queries=30)
    reply = client.guess(started["snippet"]["query"], goal=1)    # or not_sure=True
"""

from __future__ import annotations

import secrets
import time

import numpy as np
import zenoh

from learners.observer import Layout, Snippet, layout_of
from learners.scene import Scene
from protocols import keys
from protocols.messages import GUESS, GUESS_REPLY, GUESSING_START, GUESSING_STARTED
from services.bus import query
from sim.observers import SimulatedObserver

START_TIMEOUT_S = 60.0  # a new scene's query pool takes a few seconds to build


class GuessingClient:
    """One guessing session of one user."""

    def __init__(self, zsession: zenoh.Session, user: str, name: str | None = None):
        self.zenoh = zsession
        self.user = keys.check_name("user", user)
        self.session = keys.check_name("session", name or secrets.token_hex(4))

    def start(self, seed: int = 0, queries: int = 30, mode: str = "active", sure: float = 0.0):
        """The scene, the model version resumed from, and the first snippet."""
        return query(
            self.zenoh,
            keys.session_key(self.user, self.session, "guessing"),
            GUESSING_START.dump(seed=seed, queries=queries, mode=mode, sure=sure),
            GUESSING_STARTED,
            timeout=START_TIMEOUT_S,
        )

    def guess(
        self, query_id: int, goal: int | None = None, not_sure: bool = False, confidence=1.0
    ) -> dict:
        body = {"query": query_id, "confidence": confidence, "not_sure": not_sure}
        if goal is not None:
            body["goal"] = goal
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
    observer: SimulatedObserver, layout: Layout, snippet: dict, rng: np.random.Generator
) -> tuple[int | None, bool]:
    """What a simulated observer answers to a snippet, seen up to its stop: (goal, not sure)."""
    seen = snippet_of(snippet)
    features = observer.features(layout, seen)[-1]
    answer = observer.answer(features, rng)
    goals = len(layout.goals)
    return (None, True) if answer == goals else (answer, False)


def run_simulated_guesser(
    client: GuessingClient,
    observer: SimulatedObserver,
    seed: int,
    queries: int,
    rng: np.random.Generator,
) -> dict:
    """A whole guessing session answered by a simulated observer; the round trip from each
    guess to the next snippet (ms), and the last reply."""
    started = client.start(seed=seed, queries=queries)
    layout = layout_of(Scene.from_dict(started["scene"]))
    snippet, reply, roundtrips = started["snippet"], None, []
    while True:
        goal, not_sure = simulated_answer(observer, layout, snippet, rng)
        sent = time.perf_counter()
        reply = client.guess(snippet["query"], goal=goal, not_sure=not_sure)
        roundtrips.append((time.perf_counter() - sent) * 1e3)
        if reply["done"]:
            return {"started": started, "last": reply, "roundtrip_ms": roundtrips}
        snippet = reply["snippet"]
