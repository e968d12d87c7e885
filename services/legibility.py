"""The legibility service: guessing sessions that learn how a user reads the robot's motion.

    assist serve legibility --db ~/.local/share/assist/assist.db

A client starts a guessing session on `<user>/<session>/guessing` (assist.guessing.start/1:
the legibility scene's seed, how many queries, active or random choice, an early stop once
the belief is sure) and gets the scene and the first snippet (assist.guessing.started/1).
A snippet is a motion of the arm up to its stop: the joints at every sample (what the robot
plays), the hand's positions, approach axes and openings those joints give, and their times.
The client answers on `<user>/<session>/guess` (assist.guess/1: a goal index or not sure,
and a confidence); the service updates the user's belief (a committee of observer models
over the cue bank, learners/legibility/committee.py), stores the guess with the observer
model version it made (in one transaction), chooses the next snippet by its expected
information about the answers over the pool (learners/legibility/queries.py) and replies
with it (assist.guess.reply/2), or with `done` after the last query or once the belief is
sure.

A user's belief is rebuilt at each session's start from their stored guesses, replayed up
to the current observer model version (so a rollback with `assist models rollback --kind
observer` takes effect at the next session), and the session goes on from there.
`<user>/model/observer/current|history` answer from the store.

The scene is drawn from its seed (sim/scenes.py, pure geometry: legibility scenes keep every
object reachable); each scene's query pool is built once, by a process of its own, and kept
in a file of the user's cache (services/scene_pools.py: learners/legibility/legible.py
`pool_paths`, then every motion played by the arm's model, learners/legibility/playback.py:
10-20 s; a start on that scene waits for it, nobody else does), and a query's cues are
read from the motion as the arm plays it (where the arm cannot turn the hand as far as the
motion asks, that is what the user sees). Unless a session says
`play: false`, the robot service plays each snippet too (services/snippet_player.py).

The service is a store worker (services/store_worker.py): it holds the store's writer lock of
the role `legibility` (one legibility service per store file; the goal-learner writes the
same file under its own), taken before it announces itself; with another legibility service
on the file it refuses to start and says which (exit 1). If its worker dies (the store
failing), it withdraws its liveliness token at once and `serve` exits 1, so its supervisor
starts it again; the message it was on is left unanswered, and the next instance rebuilds
each user's belief from what was stored.
"""

from __future__ import annotations

import logging
import threading
import time
from collections import deque
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import zenoh

from learners.legibility.committee import POSTERIOR_SAMPLE
from learners.legibility.cue_bank import BANK
from learners.legibility.observer_belief import PARTICLES, user_seed
from learners.legibility.queries import Query, QuerySession, press_features
from learners.motion.limits import LimitError, playable_times
from protocols import keys
from protocols.messages import (
    GUESS,
    GUESS_REPLY,
    GUESSING_START,
    GUESSING_STARTED,
    GUESSING_STOP,
    GUESSING_STOPPED,
    OBSERVER,
)
from protocols.schema import ProtocolError
from services.native import numpy_for_threads
from services.population import user_belief
from services.scene_pools import (
    PLAY_HZ,
    ScenePool,
    built_in_a_process,
    cache_folder,
    robot,
    scene_setup,
)
from services.snippet_player import SnippetPlayer
from services.store import Store
from services.store_worker import StoreWorker, serve_until_stopped

log = logging.getLogger("assist.legibility")
IDLE_S = 600.0  # a guessing session no answer came for in this long is dropped
MAX_BUILDS = 2  # new scenes' pools being built or waiting at once (each 10-20 s of a core)
CHOOSERS = 2  # next snippets chosen at once (docs/performance.md)
SELECTIONS_KEPT = 1000  # the latest choices' times, for the stats' select_ms_p50
MAX_GUESSING_PER_USER = 4  # guessing sessions one user may hold at once (an idle one goes
# after IDLE_S)


def _eased_to_stop(times: np.ndarray, joints: np.ndarray) -> np.ndarray:
    """A snippet cut at its stop, timed so the arm comes to rest there within its limits
    (its last intervals lengthened: learners/motion/limits.py `playable_times`); where even
    that cannot be, its own times (the robot's rate limiter then brakes it)."""
    from sim.panda import panda_limits

    try:
        return playable_times(times, joints, panda_limits(), PLAY_HZ)
    except LimitError:
        return times


@dataclass
class Guessing:
    """One guessing session."""

    user: str
    session: str
    pool: ScenePool
    queries: QuerySession
    limit: int
    sure: float
    version: int | None  # the observer model version the belief is at
    press: bool = False  # press when sure: whole motions, answered with the time
    prior_version: int | None = None  # the population prior the user's lineage began from
    player: SnippetPlayer | None = None  # the robot playing the snippets, if asked
    shown: int | None = None
    active_at: float = field(default_factory=time.monotonic)


@dataclass
class Probing:
    """A probe session: one held-out motion, answered once, not learned from."""

    user: str
    session: str
    goals: int
    snippet: dict
    version: int | None  # the observer model version a legible motion was made for
    weights: list[float]  # that belief's mean cue weights (the reply's, as a guess's)
    player: SnippetPlayer | None = None
    active_at: float = field(default_factory=time.monotonic)


class LegibilityService(StoreWorker):
    """Answers `<user>/<session>/guessing` and `guess` (on its worker, which owns the
    store's writing connection of the role `legibility`, in the order they came) and the
    observer model queries. Publishes the snippets' commands to the robot when asked to
    play them (services/snippet_player.py)."""

    def __init__(self, config: zenoh.Config, db: str | None = None, pools: Path | None = None):
        self.sessions: dict[tuple[str, str], Guessing] = {}
        self.select_ms: deque[float] = deque(maxlen=SELECTIONS_KEPT)
        # the next snippets are chosen here, off the worker, so that the worker goes on to
        # the next message and CHOOSERS choices run at once (numpy frees the interpreter
        # lock for most of a choice's 20-40 ms)
        self._chooser = ThreadPoolExecutor(CHOOSERS, thread_name_prefix="choose")
        # a new scene's pool (10-20 s) is built by a child process and waited for here, off
        # the worker: its start waits for it, while everyone else's guesses go on
        self._builder = ThreadPoolExecutor(1, thread_name_prefix="pool-build")
        self._pools: dict[int, Future] = {}  # by seed (the worker's own)
        self._pools_folder = pools or cache_folder()  # their files (services/scene_pools.py)
        super().__init__("legibility", config, db)
        self._inbox_queries(keys.every_session("guessing"))
        self._inbox_queries(keys.every_session("guess"))
        self._inbox_queries(keys.every_session("stop"))
        self._quick_queries(keys.EVERY_OBSERVER_MODEL_QUERY, self._model_reply)
        self.announce()

    def not_ready(self, query: zenoh.Query) -> Future | None:
        """A guessing start on a scene whose pool is not built yet waits for its build (begun
        now if it has not been); anything else, and a start that will be refused, not."""
        try:
            _, _, topic = keys.parse_session_key(str(query.key_expr))
            if topic != "guessing" or query.payload is None:
                return None
            request = GUESSING_START.parse(query.payload.to_bytes())
        except ProtocolError:
            return None  # refused in order, by take_query
        if request["probe"] is not None:
            return None  # a probe needs no pool
        built = self._pools.get(request["seed"])
        if built is None:
            if self._building() >= MAX_BUILDS:
                return None  # refused over_quota, in order
            seed = request["seed"]
            built = self._builder.submit(built_in_a_process, seed, self._pools_folder)
            self._pools[seed] = built
        return None if built.done() else built

    def _building(self) -> int:
        return sum(not built.done() for built in self._pools.values())

    def _pool(self, seed: int) -> ScenePool:
        """A scene's pool, as its build made it (a failed build raises here, on the start
        that asked for it)."""
        built = self._pools.get(seed)
        if built is None:
            raise ProtocolError(
                "over_quota", f"{MAX_BUILDS} new scenes are being built: start again soon"
            )
        try:
            return built.result()
        except Exception:
            del self._pools[seed]  # the next start tries again
            raise

    def take_query(self, store: Store, key: str, payload: bytes) -> bytes | Future[bytes]:
        """A session's start or a guess: the first snippet, or the next one (chosen off the
        worker: the reply's future)."""
        user, session, topic = keys.parse_session_key(key)
        now = time.monotonic()
        for name, idle in list(self.sessions.items()):
            if now - idle.active_at > IDLE_S:  # its client is gone: what it answered is kept
                self._end(idle)
                log.info("user=%s session=%s guessing dropped: idle", *name)
        if (user, session) in self.sessions:
            self.sessions[(user, session)].active_at = now
        if topic == "guessing":
            return self._start(store, user, session, payload)
        if topic == "stop":
            return self._stop(user, session, payload)
        return self._guess(store, user, session, payload)

    def _stop(self, user: str, session: str, payload: bytes) -> bytes:
        """A guessing session ended by its client: forgotten, its world closed; what was
        answered is kept (each answer was stored as it came)."""
        GUESSING_STOP.parse(payload)
        running = self.sessions.get((user, session))
        if running is None:
            raise ProtocolError("unknown_session", f"no guessing session {user}/{session}")
        self._end(running)
        answered = len(running.queries.asked) if isinstance(running, Guessing) else 0
        log.info("user=%s session=%s guessing stopped answered=%d", user, session, answered)
        return GUESSING_STOPPED.dump(answered=answered)

    # --- sessions --------------------------------------------------------------------------

    def _start(
        self, store: Store, user: str, session: str, payload: bytes
    ) -> bytes | Future[bytes]:
        request = GUESSING_START.parse(payload)
        if (user, session) in self.sessions:
            raise ProtocolError("wrong_schema", f"guessing session {session!r} is running")
        if sum(u == user for u, _ in self.sessions) >= MAX_GUESSING_PER_USER:
            raise ProtocolError(
                "over_quota",
                f"{MAX_GUESSING_PER_USER} guessing sessions of this user are running: "
                "answer or leave one",
            )
        if request["probe"] is not None:
            return self._start_probe(store, user, session, request)
        pool = self._pool(request["seed"])
        # the user's guesses of the current version and its ancestors replayed in order from
        # the prior they began from; a new user starts from the current population prior
        belief, version, prior_version = user_belief(store, user)
        queries = QuerySession(
            pool.pool,
            belief,
            request["mode"] == "active",
            user_seed(user) + request["seed"],
            press=request["press"],
        )
        running = Guessing(
            user,
            session,
            pool,
            queries,
            min(request["queries"], queries.available),
            request["sure"],
            version,
            request["press"],
            prior_version,
        )
        if request["play"]:
            running.player = SnippetPlayer(
                self.zenoh, user, session, request["seed"], self.instance
            )
        self.sessions[(user, session)] = running
        log.info(
            "user=%s session=%s guessing started seed=%d queries=%d press=%s version=%s",
            user,
            session,
            request["seed"],
            running.limit,
            running.press,
            version,
        )
        body = {"scene": pool.scene.to_dict(), "queries": running.limit}
        if version is not None:
            body["model_version"] = version
        return self._then_next(
            running, lambda snippet: GUESSING_STARTED.dump(**body, snippet=snippet)
        )

    def _start_probe(self, store: Store, user: str, session: str, request: dict) -> bytes:
        """A probe: the motion to its goal, predictable or legible for the user's observer
        model now (its posterior sample, as legible P makes it), shown whole."""
        from learners.legibility.probes import probe_motion  # torch, as the pool's

        probe = request["probe"]
        scene, layout, fields, start = scene_setup(request["seed"])
        goal = probe["goal"]
        if goal >= len(scene.objects):
            raise ProtocolError(
                "out_of_range", f"probe goal {goal} is not one of the scene's {len(scene.objects)}"
            )
        belief, version, _ = user_belief(store, user)
        theta = belief.sample(POSTERIOR_SAMPLE) if probe["motion"] == "legible" else None
        from sim.panda import panda_limits

        limits = panda_limits()
        joints, shown = probe_motion(
            robot(),
            scene,
            layout,
            fields[goal],
            start,
            goal,
            theta,
            limits.velocity,
        )
        try:  # timed as the arm can play it, slowed only where it must be (one motion)
            times = playable_times(shown.times, joints, limits, PLAY_HZ, where_needed=True)
        except LimitError as error:
            raise ProtocolError(
                "out_of_range", f"the probe's motion passes the arm's limits: {error}"
            ) from None
        snippet = {
            "query": 0,
            "times": times.tolist(),
            "joints": joints.tolist(),
            "positions": shown.positions.tolist(),
            "approach": shown.approach.tolist(),
            "aperture": shown.aperture.tolist(),
            "stop_s": float(times[-1]),
            "press": True,
        }
        weights = belief.mean().weights.tolist()
        running = Probing(user, session, len(scene.objects), snippet, version, weights)
        if request["play"]:
            running.player = SnippetPlayer(
                self.zenoh, user, session, request["seed"], self.instance
            )
            running.player.play(snippet)
        self.sessions[(user, session)] = running
        log.info(
            "user=%s session=%s probe started seed=%d motion=%s version=%s",
            user,
            session,
            request["seed"],
            probe["motion"],
            version,
        )
        body = {"scene": scene.to_dict(), "queries": 1, "snippet": snippet}
        if version is not None:
            body["model_version"] = version
        return GUESSING_STARTED.dump(**body)

    def _end(self, running: Guessing | Probing) -> None:
        """A session over: forgotten, and its world on the robot closed (off this thread)."""
        self.sessions.pop((running.user, running.session), None)
        if running.player is not None:
            threading.Thread(target=running.player.close, name="close-world", daemon=True).start()

    def _then_next(self, running: Guessing, reply: Callable[[dict], bytes]) -> Future[bytes]:
        """The reply `reply(snippet)` with the session's next snippet, chosen on a chooser;
        until it is chosen, no guess of the session is taken (none is shown)."""
        running.shown = None
        return self._chooser.submit(lambda: reply(self._next(running)))

    def _next(self, running: Guessing) -> dict:
        started = time.perf_counter()
        index = running.queries.next_query()
        self.select_ms.append((time.perf_counter() - started) * 1e3)
        running.shown = index
        snippet = self._snippet(running, index)
        live = self.sessions.get((running.user, running.session)) is running
        if running.player is not None and live:  # a session stopped meanwhile plays nothing
            running.player.play(snippet)
        return snippet

    def _snippet(self, running: Guessing, index: int) -> dict:
        """The query's motion as the arm plays it, up to its stop (press when sure: all of it)."""
        query = running.pool.pool[index]
        played = running.pool.play(query)
        stop = len(played.snippet.times) - 1 if running.press else query.stop_index
        shown = slice(0, stop + 1)
        times = played.snippet.times[shown]
        if stop < len(played.snippet.times) - 1:
            times = _eased_to_stop(times, played.joints[shown])
        return {
            "query": index,
            "times": times.tolist(),
            "joints": played.joints[shown].tolist(),
            "positions": played.snippet.positions[shown].tolist(),
            "approach": played.snippet.approach[shown].tolist(),
            "aperture": played.snippet.aperture[shown].tolist(),
            "stop_s": float(times[-1]),
            "press": running.press,
        }

    def _guess(
        self, store: Store, user: str, session: str, payload: bytes
    ) -> bytes | Future[bytes]:
        guess = GUESS.parse(payload)
        running = self.sessions.get((user, session))
        if running is None:
            raise ProtocolError("unknown_session", f"no guessing session {user}/{session}")
        if isinstance(running, Probing):
            return self._probe_answer(running, guess)
        if guess["query"] != running.shown:
            what = "answered already" if guess["query"] in running.queries.asked else "not shown"
            raise ProtocolError("unknown_query", f"query {guess['query']} was {what}")
        goals = len(running.pool.scene.objects)
        if guess["not_sure"] == (guess["goal"] is not None):
            raise ProtocolError("wrong_schema", "a guess names a goal or is not_sure, one of them")
        if not guess["not_sure"] and guess["goal"] >= goals:
            raise ProtocolError(
                "out_of_range", f"goal {guess['goal']} is not one of the scene's {goals} goals"
            )
        answer = goals if guess["not_sure"] else guess["goal"]
        index = running.shown
        query = running.pool.pool[index]
        features = self._evidence(running, query, guess.get("pressed_at"))
        belief = running.queries.belief
        running.queries.record(index, answer, features)
        mean = belief.mean()
        params = {
            "weights": mean.weights.tolist(),
            "cues": list(BANK),  # what each weight is of
            "beta": float(mean.beta),
            "threshold": float(mean.threshold),
            "members": belief.model_weights,  # each model family's posterior probability
            # the posterior sample legible motion is made for, rows of weights, beta, tau
            "sample": np.round(belief.sample(POSTERIOR_SAMPLE).rows(), 6).tolist(),
            "parent": running.version,  # the belief is the parent's and this guess
            "prior_version": running.prior_version,  # None: the flat prior
            "seed": user_seed(user),
            "particles": PARTICLES,
            "rule": running.queries.rule,
        }
        metrics = {"session": session, "answered": len(running.queries.asked)}
        version = store.add_guess(
            {
                "user": user,
                "session": session,
                "query_index": index,
                "query": {
                    **query.describe(),
                    "scene_seed": running.pool.scene.seed,
                    "camera": guess.get("camera"),  # where the person watched from, if given
                },
                "features": features,
                "answer": answer,
                "confidence": guess["confidence"],
                "pressed_at": guess.get("pressed_at"),
            },
            params,
            metrics,
        )
        running.version = version
        self.count("guesses")
        done = len(running.queries.asked) >= running.limit or belief.spread() <= running.sure
        body = {
            "model_version": version,
            "answered": len(running.queries.asked),
            "weights": mean.weights.tolist(),
            "done": done,
        }
        if done:
            self._end(running)
            log.info("user=%s session=%s guessing done version=%d", user, session, version)
            return GUESS_REPLY.dump(**body)
        return self._then_next(running, lambda snippet: GUESS_REPLY.dump(**body, snippet=snippet))

    def _probe_answer(self, running: Probing, guess: dict) -> bytes:
        """A probe's answer, checked; nothing learned or stored (the client that chose the
        goal records it), the session over."""
        if guess["query"] != 0:
            raise ProtocolError("unknown_query", f"query {guess['query']} was not shown")
        if guess["not_sure"] == (guess["goal"] is not None):
            raise ProtocolError("wrong_schema", "a guess names a goal or is not_sure, one of them")
        if not guess["not_sure"] and guess["goal"] >= running.goals:
            raise ProtocolError(
                "out_of_range", f"goal {guess['goal']} is not one of the scene's {running.goals}"
            )
        pressed_at = guess.get("pressed_at")
        if pressed_at is None:
            raise ProtocolError("wrong_schema", "a probe's answer needs pressed_at")
        if pressed_at > running.snippet["stop_s"] + 1e-9:
            raise ProtocolError(
                "out_of_range",
                f"pressed_at {pressed_at:.3f} s is past the motion's "
                f"{running.snippet['stop_s']:.3f} s",
            )
        self._end(running)
        self.count("probes")
        log.info("user=%s session=%s probe answered", running.user, running.session)
        body = {"answered": 1, "weights": running.weights, "done": True}
        if running.version is not None:
            body["model_version"] = running.version
        return GUESS_REPLY.dump(**body)

    @staticmethod
    def _evidence(running: Guessing, query: Query, pressed_at: float | None) -> np.ndarray:
        """What the answer is evidence of: the cues at the query's stop; or, pressed when
        sure, at the checkpoints before the press and at it (learners/legibility/queries.py)."""
        if running.press != (pressed_at is not None):
            needs = "needs pressed_at" if running.press else "takes no pressed_at"
            raise ProtocolError("wrong_schema", f"an answer in this session {needs}")
        if pressed_at is None:
            return query.features
        duration = float(query.snippet.times[-1])
        if pressed_at > duration + 1e-9:
            raise ProtocolError(
                "out_of_range",
                f"pressed_at {pressed_at:.3f} s is past the motion's {duration:.3f} s",
            )
        return press_features(running.pool.layout, query, pressed_at)

    # --- model queries, from the store (a reading connection per thread) -------------------

    def _model_reply(self, key: str, payload: bytes) -> bytes:
        user, what = keys.parse_observer_model_key(key)
        return self._model_query(user, OBSERVER, what)

    def stats(self) -> dict:
        out = super().stats()
        out["sessions"] = [f"{u}/{s}" for u, s in list(self.sessions)]
        out["select_ms_p50"] = float(np.median(self.select_ms)) if self.select_ms else None
        return out

    def _worker_stopped(self) -> None:
        """The snippets still playing stop (the robot frees their worlds once this service's
        liveliness goes); no build waiting starts."""
        self._builder.shutdown(wait=False, cancel_futures=True)
        self._chooser.shutdown(wait=False, cancel_futures=True)
        for running in list(self.sessions.values()):
            if running.player is not None:
                running.player.stop()


def serve(
    config: zenoh.Config,
    stop: threading.Event | None = None,
    db: str | None = None,
    pools: str | None = None,
) -> None:
    """Until `stop` (or Ctrl-C); SystemExit(1) when the store cannot be had (the reason is
    the last line logged) or the worker died, so a supervisor starts it again."""
    with numpy_for_threads():  # CHOOSERS choices side by side (services/native.py)
        serve_until_stopped(
            "legibility",
            lambda: LegibilityService(config, db, Path(pools) if pools else None),
            stop,
            db,
        )
