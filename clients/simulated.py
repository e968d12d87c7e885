"""Simulated users (sim/users.py) as Zenoh clients of running services.

    assist simulate --users 4 --difficulty hard --arbitration aggressive

Each simulated user is a Teleoperator driven through its session by clients/runner.py, on
the simulated clock by default (as fast as the services go, and in lockstep: exactly the
episodes the in-process study runs) or on the real clock (at 100 Hz, as a person).
`ServicesRunner` runs the study's sessions (sim/study.py) this way.
"""

from __future__ import annotations

import dataclasses
import logging
import threading
from collections.abc import Callable, Iterator
from concurrent.futures import ThreadPoolExecutor, as_completed

import numpy as np
import zenoh

from clients.runner import SessionRunner
from learners.base.scene import Scene
from protocols.messages import DEMO, ERROR, SessionOptions
from protocols.schema import ProtocolError
from sim.episode import EpisodeResult, EpisodeSpec, result_of
from sim.study import SessionOutcome, SessionPlan
from sim.users import STRATEGIES, sample_user

log = logging.getLogger("assist.simulate")
DEMO_WAIT_S = 10.0


class SimulatedSession:
    """A simulated user's session: episodes one after another, each answered with its demo
    (kept in `demos`, by episode)."""

    def __init__(
        self, zsession: zenoh.Session, user: str, options: SessionOptions, max_time: float = 40.0
    ):
        self.demos: dict[int, dict] = {}
        self.errors: list[dict] = []
        self._demo_ready = threading.Condition()
        self.runner = SessionRunner(
            zsession, user, options, {"demo": self._on_demo, "error": self._on_error}
        )
        self.client = self.runner.client
        self.scene = Scene.from_dict(self.client.started["scene"])
        self.max_ticks = round(max_time / self.runner.dt)

    def _on_demo(self, payload: bytes) -> None:
        demo = DEMO.parse(payload)
        with self._demo_ready:
            self.demos[demo["episode"]] = demo
            self._demo_ready.notify_all()

    def _on_error(self, payload: bytes) -> None:
        error = ERROR.parse(payload)
        self.errors.append(error)
        self.runner.last_error = error["message"]
        log.warning(
            "user=%s session=%s error %s: %s",
            self.client.user,
            self.client.session,
            error["code"],
            error["message"],
        )

    def _demo(self, episode: int) -> dict:
        with self._demo_ready:
            if not self._demo_ready.wait_for(lambda: episode in self.demos, DEMO_WAIT_S):
                raise ProtocolError("unavailable", f"no demo for episode {episode}")
            return self.demos[episode]

    def run(self, specs: list[EpisodeSpec]) -> list[EpisodeResult]:
        """Play the episodes in order, end the session, and return each one's result."""
        first = specs[0] if specs else None
        if first and first.arbitration != self.runner.options.arbitration:
            raise ValueError("the first episode runs under the session's arbitration")
        if first and first.robot_wrong is not None:  # its trial would come with the start,
            # and the user's target is drawn once the scene the start answers with is known
            raise ValueError("the first episode cannot be one with the robot made wrong")
        played = []
        try:
            for index, spec in enumerate(specs):
                if index > 0:
                    self.runner.next_episode(spec.arbitration, spec.trial())
                episode = self.runner.episode
                user = spec.user(self.scene, self.runner.dt)
                outcome = self.runner.play(user, self.max_ticks)
                if outcome.closed and outcome.inputs:
                    # the close must be handled before the next episode is asked for,
                    # or the assist service would count this one as restarted
                    self._demo(episode)
                played.append((spec, episode, outcome.inputs))
            self.client.end()
            return [
                result_of(self._demo(e) if inputs else self._empty(), spec.goal, spec.keep_trace)
                for spec, e, inputs in played
            ]
        finally:
            self.client.close()

    def _empty(self) -> dict:
        """An episode closed before any input: no demo comes for it."""
        empty: list = []
        return {
            "ticks": 0,
            "outcome": "closed",
            "at_goal": None,
            "dt": self.runner.dt,
            "time": empty,
            "position": empty,
            "posterior": empty,
        }


class ServicesRunner:
    """The study's sessions (sim/study.py), each simulated user a client of the services on
    the simulated clock, up to `concurrency` sessions at once."""

    def __init__(self, zsession: zenoh.Session, concurrency: int = 8):
        self.zsession = zsession
        self.concurrency = concurrency

    def _session(self, plan: SessionPlan) -> SessionOutcome:
        options = SessionOptions(
            seed=plan.scene_seed,
            difficulty=plan.difficulty,
            arbitration=plan.cells[0][1],
            clock="sim",
            policy=plan.policy,
        )
        session = SimulatedSession(self.zsession, plan.name, options, plan.max_time)
        goals = len(session.scene.objects)
        return SessionOutcome(plan, goals, session.run(plan.episodes(goals)))

    def run(self, plans: list[SessionPlan]) -> Iterator[SessionOutcome]:
        with ThreadPoolExecutor(self.concurrency, thread_name_prefix="sim-user") as pool:
            futures = [pool.submit(self._session, plan) for plan in plans]
            try:
                for future in as_completed(futures):  # as they end: progress shows at once
                    yield future.result()
            except BaseException:
                for future in futures:
                    future.cancel()
                raise


def simulate_users(
    zsession: zenoh.Session,
    users: int,
    episodes: int,
    options: SessionOptions,
    seed: int,
    strategy: str | None = None,
    on_episode: Callable[[str, int, EpisodeResult], None] | None = None,
) -> list[tuple[str, EpisodeResult]]:
    """`users` simulated users at once (strategies in turn unless one is given), each in
    its own session of `episodes` episodes with a goal drawn anew each time."""

    def one(index: int) -> list[tuple[str, EpisodeResult]]:
        rng = np.random.default_rng([seed, index])
        kind = strategy or STRATEGIES[index % len(STRATEGIES)]
        name = f"sim-{kind}-{seed}-{index}"
        mine = dataclasses.replace(options, seed=seed * 1000 + index)
        session = SimulatedSession(zsession, name, mine)
        params = sample_user(kind, rng)
        n_goals = len(session.scene.objects)
        specs = [
            EpisodeSpec(
                params, int(rng.integers(n_goals)), options.arbitration, int(rng.integers(2**31))
            )
            for _ in range(episodes)
        ]
        results = session.run(specs)
        for episode, result in enumerate(results):
            if on_episode is not None:
                on_episode(name, specs[episode].goal, result)
        return [(name, r) for r in results]

    with ThreadPoolExecutor(users, thread_name_prefix="sim-user") as pool:
        return [pair for result in pool.map(one, range(users)) for pair in result]
