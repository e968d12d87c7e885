"""Simulated users (sim/users.py) as Zenoh clients of running services.

    assist simulate --users 4 --difficulty hard --arbitration aggressive

On the simulated clock (the default for simulated users) each user answers state k with
input k and the robot runs tick k + 1 as soon as the command arrives, so sessions run as
fast as the services can go, and in lockstep, exactly as the in-process study would. On the
real clock the user acts at 100 Hz on whatever state it saw last, as a person does.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np
import zenoh

from protocols.messages import DEMO, ERROR, STATE
from protocols.schema import ProtocolError
from services.client import SessionClient
from services.wire import scene_from_message
from sim.episode import Trace, settled_fraction
from sim.scenes import Scene
from sim.study import (
    P_DIFFICULTIES,
    P_MODES,
    TRACE_CELL,
    EpisodeRecord,
    StudyConfig,
    StudyResult,
    episode_cells,
    p_row,
    p_scene_seed,
    p_user,
    plan_user,
    scene_seed,
    summarize_predictions,
)
from sim.users import SimulatedUser, UserParams

log = logging.getLogger("assist.simulate")
STALL_S = 20.0  # no state for this long: the session is stuck, say so rather than hang
DEMO_WAIT_S = 10.0


@dataclass(frozen=True)
class EpisodeSpec:
    params: UserParams
    goal: int
    arbitration: str
    noise_seed: int
    decoy: int | None = None


@dataclass
class EpisodeOutcome:
    spec: EpisodeSpec
    demo: dict
    success: bool
    time_s: float
    frac_correct: float
    settled_at: float
    correct: np.ndarray


def outcome_of(spec: EpisodeSpec, demo: dict) -> EpisodeOutcome:
    ticks = demo["ticks"]
    posterior = np.array(demo["posterior"]).reshape(ticks, -1)
    correct = posterior.argmax(axis=1) == spec.goal if ticks else np.zeros(0, dtype=bool)
    return EpisodeOutcome(
        spec,
        demo,
        success=demo["outcome"] == "closed" and demo["at_goal"] == spec.goal,
        time_s=ticks * demo["dt"],
        frac_correct=float(correct.mean()) if ticks else 0.0,
        settled_at=settled_fraction(correct),
        correct=correct,
    )


class _Episode:
    """One episode of one simulated user: answers each state with an input."""

    def __init__(self, client: SessionClient, user: SimulatedUser, episode: int, max_ticks: int):
        self.client, self.user, self.episode, self.max_ticks = client, user, episode, max_ticks
        self.done = threading.Event()
        self.closed = False
        self.last_progress = time.monotonic()

    def step(self, state: dict) -> None:
        if state["episode"] != self.episode or self.done.is_set():
            return
        self.last_progress = time.monotonic()
        tick = state["tick"]
        if tick >= self.max_ticks:
            self.done.set()
            return
        act = self.user.act(
            state["time"],
            np.array(state["position"]),
            np.array(state["orientation"]),
            np.array(state["linear_velocity"]),
        )
        if act.close:
            self.closed = True
            self.client.send((0.0, 0.0, 0.0), close=True, tick=tick)
            self.done.set()
            return
        self.client.send(act.linear.tolist(), act.angular.tolist(), tick=tick)


class SimulatedSession:
    """A simulated user's session: episodes one after another, each answered with its demo."""

    def __init__(
        self,
        zsession: zenoh.Session,
        user: str,
        seed: int,
        difficulty: str,
        arbitration: str,
        clock: str = "sim",
        max_time: float = 40.0,
        prediction: str = "straight",
    ):
        self.clock = clock
        self._current: _Episode | None = None
        self._demos: dict[int, dict] = {}
        self._demo_ready = threading.Condition()
        self.errors: list[dict] = []
        self._state: dict | None = None
        self.client = SessionClient.start(
            zsession,
            user,
            seed=seed,
            difficulty=difficulty,
            arbitration=arbitration,
            clock=clock,
            subscriptions={"state": self._on_state, "demo": self._on_demo, "error": self._on_error},
            prediction=prediction,
        )
        started = self.client.started
        self.scene: Scene = scene_from_message(started["scene"])
        self.dt = 1.0 / started["control_hz"]
        self.max_ticks = round(max_time / self.dt)
        self.arbitration = arbitration
        if self._state is None:
            self._state = started["state"]

    def _on_state(self, payload: bytes) -> None:
        try:
            state = STATE.parse(payload)
        except ProtocolError as error:
            log.warning("user=%s bad state: %s", self.client.user, error)
            return
        self._state = state
        current = self._current
        if current is not None and self.clock == "sim":
            current.step(state)

    def _on_demo(self, payload: bytes) -> None:
        demo = DEMO.parse(payload)
        with self._demo_ready:
            self._demos[demo["episode"]] = demo
            self._demo_ready.notify_all()

    def _on_error(self, payload: bytes) -> None:
        error = ERROR.parse(payload)
        self.errors.append(error)
        log.warning(
            "user=%s session=%s error %s: %s",
            self.client.user,
            self.client.session,
            error["code"],
            error["message"],
        )

    def _demo(self, episode: int) -> dict:
        with self._demo_ready:
            if not self._demo_ready.wait_for(lambda: episode in self._demos, DEMO_WAIT_S):
                raise ProtocolError("unavailable", f"no demo for episode {episode}")
            return self._demos[episode]

    def run(self, specs: list[EpisodeSpec]) -> list[EpisodeOutcome]:
        """Play the episodes in order, end the session, and return each one's outcome."""
        if specs and specs[0].arbitration != self.arbitration:
            raise ValueError("the first episode runs under the session's arbitration")
        episodes = []
        try:
            for index, spec in enumerate(specs):
                if index > 0:
                    self._state = self.client.next_episode(spec.arbitration)["state"]
                episode = self.client.episode
                if self._play(spec, episode):
                    # the close must be handled before the next episode is asked for,
                    # or the assist service would count this one as restarted
                    self._demo(episode)
                episodes.append(episode)
            self.client.end()
            pairs = zip(specs, episodes, strict=True)
            return [outcome_of(spec, self._demo(e)) for spec, e in pairs]
        finally:
            self.client.close()

    def _play(self, spec: EpisodeSpec, episode: int) -> bool:
        """Run one episode to its end; True if the user closed the gripper."""
        user = SimulatedUser(
            spec.params,
            self.scene,
            spec.goal,
            np.random.default_rng(spec.noise_seed),
            self.dt,
            decoy=spec.decoy,
        )
        current = _Episode(self.client, user, episode, self.max_ticks)
        self._current = current
        if self.clock == "sim":
            current.step(self._state)
            while not current.done.wait(0.5):
                if time.monotonic() - current.last_progress > STALL_S:
                    last = self.errors[-1]["message"] if self.errors else "no error reported"
                    tick = self._state["tick"]
                    where = f"{self.client.user}/{self.client.session} at tick {tick}"
                    raise ProtocolError("unavailable", f"session {where} stalled: {last}")
        else:
            started = time.monotonic()
            for n in range(self.max_ticks):
                time.sleep(max(0.0, started + n * self.dt - time.monotonic()))
                state = dict(self._state, episode=episode, tick=n)
                current.step(state)
                if current.done.is_set():
                    break
        self._current = None
        return current.closed


def run_study_over_services(
    zsession: zenoh.Session,
    config: StudyConfig,
    concurrency: int = 8,
    on_progress: Callable[[int], None] | None = None,
) -> StudyResult:
    """The study of sim/study.py, each simulated user a Zenoh client of the services, on
    the simulated clock; up to `concurrency` sessions at once."""
    jobs = [
        (difficulty, scene, s, strategy)
        for difficulty in config.difficulties
        for scene in range(config.scenes)
        for s, strategy in enumerate(config.strategies)
    ]
    result = StudyResult(config)
    cells = episode_cells(config)

    def job(difficulty: str, scene: int, s: int, strategy: str):
        seed = scene_seed(config, difficulty, scene)
        user = f"sim-{config.seed}-{difficulty}-{scene}-{strategy}"
        first_mode = cells[0][1]
        session = SimulatedSession(
            zsession, user, seed, difficulty, first_mode, "sim", config.max_time
        )
        n_goals = len(session.scene.objects)
        plan = plan_user(config, difficulty, scene, s, strategy, n_goals)
        specs = [
            EpisodeSpec(
                plan.params,
                plan.goal,
                mode,
                plan.noise_seed,
                plan.decoy if condition == "wrong" else None,
            )
            for condition, mode in cells
        ]
        outcomes = session.run(specs)
        records, trace = [], None
        for (condition, mode), out in zip(cells, outcomes, strict=True):
            records.append(
                EpisodeRecord.of(difficulty, scene, strategy, condition, mode, n_goals, out)
            )
            if scene == 0 and (difficulty, strategy, condition, mode) == TRACE_CELL:
                demo = out.demo
                trace = Trace(
                    np.array(demo["time"]),
                    np.array(demo["position"]),
                    np.array(demo["posterior"])[:, plan.goal],
                    out.correct,
                )
        return records, trace

    with ThreadPoolExecutor(concurrency, thread_name_prefix="sim-user") as pool:
        futures = [pool.submit(job, *j) for j in jobs]
        try:
            for future in futures:
                records, trace = future.result()
                result.records.extend(records)
                if trace is not None:
                    result.trace = trace
                if on_progress is not None:
                    on_progress(len(records))
        except BaseException:
            for future in futures:
                future.cancel()
            raise
    result.records.sort(key=lambda r: (r.difficulty, r.scene, r.strategy, r.condition, r.mode))
    return result


def compare_predictions_over_services(
    zsession: zenoh.Session,
    scenes: int,
    seed: int = 0,
    concurrency: int = 8,
    on_progress: Callable[[int], None] | None = None,
) -> dict:
    """sim.study.compare_predictions with each user a Zenoh client on the simulated clock:
    a session per user and P (the assist service plans the optimised P from the scene in
    the robot's message). The same users, goals and seeds as in process."""
    from sim.users import STRATEGIES

    def job(difficulty: str, scene: int, s: int, mode: str) -> dict:
        name = f"p-{seed}-{difficulty}-{scene}-{STRATEGIES[s]}-{mode}"
        world_seed = p_scene_seed(seed, difficulty, scene)
        session = SimulatedSession(
            zsession, name, world_seed, difficulty, "aggressive", "sim", prediction=mode
        )
        params, goal, noise_seed = p_user(seed, difficulty, scene, s, len(session.scene.objects))
        out = session.run([EpisodeSpec(params, goal, "aggressive", noise_seed)])[0]
        return p_row(difficulty, scene, s, mode, out.success, out.time_s)

    jobs = [
        (d, k, s, mode)
        for d in P_DIFFICULTIES
        for k in range(scenes)
        for s in range(len(STRATEGIES))
        for mode in P_MODES
    ]
    rows = []
    with ThreadPoolExecutor(concurrency, thread_name_prefix="sim-user") as pool:
        futures = [pool.submit(job, *j) for j in jobs]
        try:
            for future in futures:
                rows.append(future.result())
                if on_progress is not None:
                    on_progress(1)
        except BaseException:
            for future in futures:
                future.cancel()
            raise
    return summarize_predictions(rows, scenes)


def simulate_users(
    zsession: zenoh.Session,
    users: int,
    episodes: int,
    difficulty: str,
    arbitration: str,
    clock: str,
    seed: int,
    strategy: str | None = None,
    on_episode: Callable[[str, EpisodeOutcome], None] | None = None,
    prediction: str = "straight",
) -> list[tuple[str, EpisodeOutcome]]:
    """`users` simulated users at once (strategies in turn unless one is given), each in
    its own session of `episodes` episodes with a goal drawn anew each time."""
    from sim.users import STRATEGIES, sample_user

    def one(index: int) -> list[tuple[str, EpisodeOutcome]]:
        rng = np.random.default_rng([seed, index])
        kind = strategy or STRATEGIES[index % len(STRATEGIES)]
        name = f"sim-{kind}-{seed}-{index}"
        session = SimulatedSession(
            zsession,
            name,
            seed * 1000 + index,
            difficulty,
            arbitration,
            clock,
            prediction=prediction,
        )
        params = sample_user(kind, rng)
        n_goals = len(session.scene.objects)
        specs = [
            EpisodeSpec(params, int(rng.integers(n_goals)), arbitration, int(rng.integers(2**31)))
            for _ in range(episodes)
        ]
        outcomes = session.run(specs)
        for outcome in outcomes:
            if on_episode is not None:
                on_episode(name, outcome)
        return [(name, o) for o in outcomes]

    with ThreadPoolExecutor(users, thread_name_prefix="sim-user") as pool:
        return [pair for result in pool.map(one, range(users)) for pair in result]
