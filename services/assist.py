"""The assist service: sessions, and per session on every user input: goal posterior ->
arbitration -> blended command to the robot.

    assist serve assist -l tcp/127.0.0.1:7452

A client starts a session on `<user>/@start`; the service has the robot open a world, and
answers with the session's keys, its scene and the first state. Each input on
`<user>/<session>/input` is folded into the goal predictor (evidence from the user's own
twist), arbitration turns confidence into alpha, and (1 - alpha) U + alpha P goes to the
robot on `command` (P the straight line to the predicted goal, or with `prediction`
"optimised" the next step along CHOMP's trajectory to it, sim/planning.py); the belief
goes to the user on `belief`. Closing the gripper ends the episode; the demonstration is
published on `demo`. If the robot service disappears
(liveliness), sessions hold and tell their users; when it is back, they are reopened where
the arm was and go on.
"""

from __future__ import annotations

import logging
import multiprocessing
import os
import secrets
import sys
import threading
import time
from array import array
from concurrent.futures import ProcessPoolExecutor, ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np
import zenoh

from learners.arbitration import ARBITRATION_MODES, Arbitration, arbitration_from_spec, blend
from learners.features import DEFAULT_WEIGHTS, FEATURE_NAMES
from learners.goals import grasped_goal
from learners.policy import closest_grasp, straight_line_prediction
from learners.prediction import GoalPredictor
from protocols import keys
from protocols.messages import (
    BELIEF,
    COMMAND,
    DEMO,
    EPISODE_START,
    EPISODE_STARTED,
    INPUT,
    ROBOT_OPEN,
    ROBOT_OPENED,
    ROBOT_RESET,
    ROBOT_STATE,
    SESSION_END,
    SESSION_ENDED,
    SESSION_START,
    SESSION_STARTED,
    STATE,
    STATS,
)
from protocols.schema import ProtocolError, Schema, dumps, loads
from services.client import query_model
from services.node import ServiceNode, reply_error, split_key
from services.wire import scene_from_message
from sim.planning import PlannedPrediction
from sim.scenes import Scene

log = logging.getLogger("assist.assist")
CONTROL_HZ = 100.0
MODEL_TIMEOUT_S = 1.0
ROBOT_TIMEOUT_S = 20.0  # opening a hard scene checks every grasp: allow for a slow machine
MAX_REAL_DT = 0.05


PLANNER_NICE = 10  # the planner process yields the CPU to the services' own work


def planner_init() -> None:
    """In the planner process: die with the service, and be nice to it."""
    from services.up import die_with_parent

    die_with_parent()
    os.nice(PLANNER_NICE)


def arbitration_of(spec: str) -> Arbitration:
    try:
        return ARBITRATION_MODES.get(spec) or arbitration_from_spec(spec)
    except ValueError as exc:
        raise ProtocolError(
            "out_of_range", f"arbitration {spec!r}: {exc}; modes: {sorted(ARBITRATION_MODES)}"
        ) from None


class Recording:
    """A demonstration as it is recorded: flat columns of doubles. Rows of Python lists
    would be objects the garbage collector scans again and again while a long episode
    grows, and its pauses would show as command latency."""

    WIDTHS: ClassVar[dict[str, int]] = {
        "time": 1,
        "position": 3,
        "orientation": 4,
        "user_twist": 6,
        "command_twist": 6,
        "alpha": 1,
    }

    def __init__(self, goals: int):
        self.columns = {name: array("d") for name in self.WIDTHS}
        self.columns["posterior"] = array("d")
        self.widths = {**self.WIDTHS, "posterior": goals}

    def add(self, **row) -> None:
        for name, value in row.items():
            column = self.columns[name]
            if self.widths[name] == 1:
                column.append(value)
            else:
                column.extend(value)

    def message(self) -> dict:
        """The demo message's columns: vectors of width 1, lists of rows otherwise."""
        out = {}
        for name, column in self.columns.items():
            width = self.widths[name]
            values = column.tolist()
            out[name] = (
                values
                if width == 1
                else [values[i : i + width] for i in range(0, len(values), width)]
            )
        return out


def user_predictor(scene: Scene, weights: np.ndarray, version: int | None) -> GoalPredictor:
    """The default weights predict along straight lines (cheap, and right for path length
    in open scenes); learned weights along the cheapest clear route under them, as the
    learner assumed (learners/routes.py)."""
    obstacles = None if version is None else scene.obstacles
    return GoalPredictor(scene.goal_set(), weights, obstacles=obstacles)


@dataclass
class AssistSession:
    user: str
    session: str
    request: dict
    scene: Scene
    predictor: GoalPredictor
    arbitration_spec: str
    arbitration: Arbitration
    state: dict
    command_pub: zenoh.Publisher
    belief_pub: zenoh.Publisher
    episode: int = 0
    over: bool = False
    robot_lost: bool = False
    pending: dict | None = None
    last_input: float | None = None
    last_command: bytes | None = None
    last_command_tick: int = -1
    ticks: int = 0
    scene_message: dict | None = None
    model_version: int | None = None
    watched: bool = False
    belief_listener: object = None
    recording: Recording | None = None
    planned: PlannedPrediction | None = None  # P from the optimiser, or the straight line
    lock: threading.Lock = field(default_factory=threading.Lock)

    @property
    def clock(self) -> str:
        return self.request["clock"]


class AssistService(ServiceNode):
    def __init__(self, config: zenoh.Config):
        super().__init__("assist", config)
        self.sessions: dict[tuple[str, str], AssistSession] = {}
        self.workers = ThreadPoolExecutor(4, thread_name_prefix="assist-query")
        self.demo_writer = ThreadPoolExecutor(1, thread_name_prefix="assist-demo")
        self.robots: set[str] = set()
        self.learners: set[str] = set()
        self._pool: ProcessPoolExecutor | None = None
        self._pool_lock = threading.Lock()
        self._subs = [
            self.session.declare_subscriber(keys.all_sessions("input"), self._on_input),
            self.session.declare_subscriber(keys.all_sessions("state"), self._on_state),
            self.session.liveliness().declare_subscriber(
                f"{keys.ALIVE}/robot/*", self._on_robot_alive, history=True
            ),
            self.session.liveliness().declare_subscriber(
                f"{keys.ALIVE}/goal-learner/*", self._on_learner_alive, history=True
            ),
        ]
        self._queryables = [
            self.session.declare_queryable(keys.START_ALL, self._deferred(self._start)),
            self.session.declare_queryable(
                keys.all_sessions("episode"), self._deferred(self._next_episode)
            ),
            self.session.declare_queryable(keys.all_sessions("end"), self._deferred(self._end)),
        ]
        self.announce()

    # --- queries, answered on worker threads (they wait on the robot) -----------------------

    def _deferred(self, handler):
        def callback(query: zenoh.Query) -> None:
            self.workers.submit(self._answer, query, handler)

        return callback

    def _answer(self, query: zenoh.Query, handler) -> None:
        with query:
            try:
                payload = query.payload.to_bytes() if query.payload is not None else b""
                query.reply(query.key_expr, handler(str(query.key_expr), payload))
            except ProtocolError as error:
                user, session = split_key(str(query.key_expr))
                self.count(f"refused.{error.code}")
                log.warning(
                    "user=%s session=%s refused query %s: %s", user, session, query.key_expr, error
                )
                reply_error(query, error, self.service)
            except Exception as exc:
                self.count("refused.internal")
                log.exception("query %s failed", query.key_expr)
                reply_error(query, ProtocolError("internal", str(exc)), self.service)

    def _robot(self, user: str, session: str, verb: str, body: bytes, schema: Schema) -> dict:
        if not self.robots:
            raise ProtocolError("unavailable", "the robot service is not alive")
        for reply in self.session.get(
            keys.robot_key(user, session, verb), payload=body, timeout=ROBOT_TIMEOUT_S
        ):
            if reply.ok is not None:
                return schema.parse(reply.ok.payload.to_bytes())
            error = loads(reply.err.payload.to_bytes())
            raise ProtocolError(
                error.get("code", "internal") if isinstance(error, dict) else "internal",
                f"robot: {error.get('message') if isinstance(error, dict) else error}",
            )
        raise ProtocolError("unavailable", f"the robot did not answer {verb} in time")

    def _start(self, key: str, payload: bytes) -> bytes:
        user = keys.parse_start_key(key)
        request = SESSION_START.parse(payload or SESSION_START.dump())
        arbitration = arbitration_of(request["arbitration"])
        name = keys.check_name("session", request["session"] or secrets.token_hex(4))
        if (user, name) in self.sessions:
            raise ProtocolError("out_of_range", f"session {user}/{name} is already running")
        # the state subscriber comes first, so the robot's first state cannot be missed
        state_sub = self._state_subscriber(user, name, request["clock"])
        try:
            opened = self._open_on_robot(user, name, request)
        except BaseException:
            state_sub.undeclare()
            raise
        scene = scene_from_message(opened["scene"])
        weights, version = self._user_weights(user)
        live = AssistSession(
            user,
            name,
            request,
            scene,
            user_predictor(scene, weights, version),
            request["arbitration"],
            arbitration,
            opened["state"],
            self.session.declare_publisher(
                keys.session_key(user, name, "command"),
                express=True,
                congestion_control=zenoh.CongestionControl.BLOCK,
            ),
            self.session.declare_publisher(keys.session_key(user, name, "belief"), express=True),
        )
        live.state_sub = state_sub
        live.scene_message, live.model_version = opened["scene"], version
        live.recording = Recording(len(scene.objects))
        if request["prediction"] == "optimised":
            pool = self._planner_pool() if request["clock"] == "real" else None
            live.planned = PlannedPrediction(scene, planner=pool)
        self._watch_beliefs(live)
        self.sessions[(user, name)] = live
        self.count("sessions")
        log.info(
            "user=%s session=%s started seed=%s difficulty=%s arbitration=%s clock=%s P=%s",
            user,
            name,
            request["seed"],
            request["difficulty"],
            request["arbitration"],
            request["clock"],
            request["prediction"],
        )
        return SESSION_STARTED.dump(
            user=user,
            session=name,
            episode=0,
            keys=keys.session_keys(user, name),
            scene=opened["scene"],
            state=opened["state"],
            control_hz=CONTROL_HZ,
            arbitration=request["arbitration"],
            clock=request["clock"],
            model_version=version,
            prediction=request["prediction"],
        )

    def _planner_pool(self) -> ProcessPoolExecutor:
        """The process real-clock sessions' optimised P is planned in (started with the
        first such session): plans there cannot take the GIL from the input path. Started
        here, on a query thread that lives as long as the service, because the process
        dies with the thread that started it (PR_SET_PDEATHSIG is per thread)."""
        with self._pool_lock:
            if self._pool is None:
                self._pool = ProcessPoolExecutor(
                    1, mp_context=multiprocessing.get_context("spawn"), initializer=planner_init
                )
                self._pool.submit(int).result()  # start its process now, from this thread
            return self._pool

    def _user_weights(self, user: str) -> tuple[np.ndarray, int | None]:
        """The user's current learned weights from the goal-learner service, or the
        default ones (no learner alive, nothing learned yet, or no answer in time)."""
        if not self.learners:
            return DEFAULT_WEIGHTS, None
        try:
            model = query_model(self.session, user, timeout=MODEL_TIMEOUT_S)
        except ProtocolError as error:
            if error.code != "unknown_user":
                log.warning("user=%s no learned weights: %s", user, error)
            return DEFAULT_WEIGHTS, None
        if model["params"].get("features") != list(FEATURE_NAMES):  # learned on other features
            log.warning(
                "user=%s model v%s has features %s: default weights",
                user,
                model["version"],
                model["params"].get("features"),
            )
            return DEFAULT_WEIGHTS, None
        return np.asarray(model["params"]["weights"], dtype=float), model["version"]

    def _state_subscriber(self, user: str, name: str, clock: str):
        """Simulated clock: a callback, since a held-back input waits for its state. Real
        clock: a one-slot ring read at each input, so the ~60 states a second cost no
        Python call each (the robot's newest state is all an input needs)."""
        key = keys.session_key(user, name, "state")
        if clock == "sim":
            return self.session.declare_subscriber(key, self._on_state)
        return self.session.declare_subscriber(key, zenoh.handlers.RingChannel(1))

    def _latest_state(self, live: AssistSession) -> None:
        """Real clock: take the newest state from the ring, if one came (under live.lock)."""
        sample = live.state_sub.try_recv()
        if sample is None:
            return
        key = str(sample.key_expr)
        try:
            state = STATE.parse(sample.payload.to_bytes())
        except ProtocolError as error:
            self.refuse(error, key, live.user, live.session)
            return
        if state["episode"] == live.episode:
            live.state = state

    def _watch_beliefs(self, live: AssistSession) -> None:
        """Encode beliefs only while someone subscribes (a simulated user does not)."""

        def on_matching(status: zenoh.MatchingStatus) -> None:
            live.watched = status.matching

        live.watched = live.belief_pub.matching_status.matching
        live.belief_listener = live.belief_pub.declare_matching_listener(on_matching)

    def _open_on_robot(self, user: str, name: str, request: dict, **resume) -> dict:
        """Have the robot open the session's world (`episode`, `resume`: where it was)."""
        body = ROBOT_OPEN.dump(
            seed=request["seed"],
            difficulty=request["difficulty"],
            clock=request["clock"],
            min_goals=request["min_goals"],
            **resume,
        )
        return self._robot(user, name, "open", body, ROBOT_OPENED)

    def _live(self, key: str) -> AssistSession:
        user, session, _ = keys.parse_session_key(key)
        live = self.sessions.get((user, session))
        if live is None:
            raise ProtocolError("unknown_session", f"no session {user}/{session}")
        return live

    def _next_episode(self, key: str, payload: bytes) -> bytes:
        live = self._live(key)
        request = EPISODE_START.parse(payload or EPISODE_START.dump())
        spec = request["arbitration"] or live.arbitration_spec
        arbitration = arbitration_of(spec)
        with live.lock:
            self._finish(live, "restarted")
            live.over = True  # inputs wait for the reset below
        reply = self._robot(
            live.user,
            live.session,
            "reset",
            ROBOT_RESET.dump(episode=live.episode + 1),
            ROBOT_STATE,
        )
        weights, version = self._user_weights(live.user)
        with live.lock:
            live.episode += 1
            live.arbitration_spec, live.arbitration = spec, arbitration
            if version != live.model_version:  # learned from the last demo: use it now
                live.predictor = user_predictor(live.scene, weights, version)
                live.model_version = version
            live.state, live.pending, live.last_input = reply["state"], None, None
            live.predictor.reset()
            if live.planned is not None:
                live.planned.reset()
            live.recording, live.ticks, live.over = Recording(len(live.scene.objects)), 0, False
        log.info(
            "user=%s session=%s episode=%d arbitration=%s",
            live.user,
            live.session,
            live.episode,
            spec,
        )
        return EPISODE_STARTED.dump(
            episode=live.episode,
            arbitration=spec,
            state=reply["state"],
            model_version=live.model_version,
        )

    def _end(self, key: str, payload: bytes) -> bytes:
        live = self._live(key)
        SESSION_END.parse(payload or SESSION_END.dump())
        with live.lock:
            self._finish(live, "ended")
            live.over = True
        self.sessions.pop((live.user, live.session), None)
        live.state_sub.undeclare()
        live.belief_listener.undeclare()
        live.command_pub.undeclare()
        live.belief_pub.undeclare()
        if live.planned is not None:
            live.planned.close()
            self.count("plans", live.planned.made)
            self.count("plan_failures", live.planned.failures)
        try:
            self._robot(live.user, live.session, "close", b"", STATS)
        except ProtocolError as error:  # the session is over for us either way
            log.warning("user=%s session=%s robot close: %s", live.user, live.session, error)
        log.info(
            "user=%s session=%s ended after %d episodes", live.user, live.session, live.episode + 1
        )
        return SESSION_ENDED.dump(user=live.user, session=live.session, episodes=live.episode + 1)

    # --- the per-input path -----------------------------------------------------------------

    def _on_input(self, sample: zenoh.Sample) -> None:
        key = str(sample.key_expr)
        user, session = split_key(key)
        try:
            live = self._live(key)
            message = INPUT.parse(sample.payload.to_bytes())
            with live.lock:
                if live.over:
                    raise ProtocolError("episode_over", "the episode is over; query `episode`")
                if live.robot_lost:
                    raise ProtocolError("unavailable", "the robot service is gone; holding")
                if live.clock == "sim":
                    if message["tick"] is None:
                        raise ProtocolError("wrong_schema", "a simulated-clock input needs tick")
                    if message["tick"] > live.state["tick"]:
                        live.pending = message  # its state has not arrived yet
                        return
                    if message["tick"] < live.state["tick"]:
                        raise ProtocolError(
                            "out_of_order",
                            f"input for tick {message['tick']}, the robot is at "
                            f"{live.state['tick']}",
                        )
                else:
                    self._latest_state(live)
                self._assist(live, message)
        except ProtocolError as error:
            self.refuse(error, key, user, session)
        except Exception as exc:
            self.refuse(ProtocolError("internal", str(exc)), key, user, session)
            log.exception("input on %s failed", key)

    def _on_state(self, sample: zenoh.Sample) -> None:
        key = str(sample.key_expr)
        user, session = split_key(key)
        live = self.sessions.get((user, session))
        if live is None:
            return  # a session that ended moments ago
        try:
            state = STATE.parse(sample.payload.to_bytes())
        except ProtocolError as error:
            self.refuse(error, key, user, session)
            return
        with live.lock:
            if state["episode"] != live.episode or state["tick"] < live.state["tick"]:
                return
            live.state = state
            pending = live.pending
            if pending is not None and pending["tick"] == state["tick"] and not live.over:
                live.pending = None
                try:
                    self._assist(live, pending)
                except Exception as exc:
                    self.refuse(ProtocolError("internal", str(exc)), key, user, session)
                    log.exception("input on %s failed", key)

    def _assist(self, live: AssistSession, message: dict) -> None:
        """Belief, arbitration and the blended command for one input (under live.lock)."""
        state = live.state
        position, orientation = np.array(state["position"]), np.array(state["orientation"])
        if message["close"]:
            self._finish(live, "closed")
            if live.clock == "real":
                self._command(live, np.zeros(6), close=True, sent_ns=message["sent_ns"])
            return
        if live.clock == "sim":
            dt = 1.0 / CONTROL_HZ
        else:
            now = time.monotonic()
            dt = 1.0 / CONTROL_HZ if live.last_input is None else now - live.last_input
            dt, live.last_input = min(max(dt, 0.0), MAX_REAL_DT), now
        linear, angular = np.array(message["linear"]), np.array(message["angular"])
        posterior = live.predictor.update(position, orientation, linear, angular, dt)
        predicted = int(np.argmax(posterior))
        confidence = live.arbitration.confidence_of(posterior)
        alpha = live.arbitration.alpha(confidence)
        user_twist = np.concatenate([linear, angular])
        twist = user_twist
        if alpha > 0.0:
            if live.planned is None:
                grasp = closest_grasp(live.predictor.goals, predicted, position, orientation)
                p = straight_line_prediction(position, orientation, grasp)
            else:
                p = live.planned(predicted, position, orientation, np.array(state["joints"]))
            twist = blend(twist, p, alpha)
        self._command(live, twist, close=False, sent_ns=message["sent_ns"])
        live.belief_pub.put(
            BELIEF.dump(
                episode=live.episode,
                tick=state["tick"],
                posterior=posterior.tolist(),
                predicted=predicted,
                confidence=float(confidence),
                alpha=float(alpha),
                status="assisting",
            )
        )
        live.recording.add(
            time=state["time"],
            position=state["position"],
            orientation=state["orientation"],
            user_twist=user_twist,
            command_twist=twist,
            posterior=posterior,
            alpha=float(alpha),
        )
        live.ticks += 1

    def _command(self, live: AssistSession, twist, close: bool, sent_ns) -> None:
        tick = live.state["tick"] if live.clock == "sim" else live.ticks
        body = {
            "episode": live.episode,
            "tick": tick,
            "twist": np.asarray(twist).tolist(),
            "close": close,
        }
        if sent_ns is not None:
            body["sent_ns"] = sent_ns
        payload = COMMAND.dump(**body)
        live.last_command, live.last_command_tick = payload, tick
        live.command_pub.put(payload)

    def _finish(self, live: AssistSession, outcome: str) -> None:
        """End the running episode (under live.lock): publish its demonstration."""
        if live.over:
            return
        live.over = True
        state = live.state
        at_goal = None
        if outcome == "closed":
            at_goal = grasped_goal(
                live.predictor.goals, np.array(state["position"]), np.array(state["orientation"])
            )
        header = {
            "user": live.user,
            "session": live.session,
            "episode": live.episode,
            "outcome": outcome,
            "at_goal": at_goal,
            "ticks": live.ticks,
            "dt": 1.0 / CONTROL_HZ,
            "arbitration": live.arbitration_spec,
            "clock": live.clock,
            "goals": list(live.predictor.goals.names),
            "scene": live.scene_message,
            "model_version": live.model_version,
        }
        key = keys.session_key(live.user, live.session, "demo")
        self.demo_writer.submit(self._publish_demo, key, header, live.recording)
        live.belief_pub.put(
            BELIEF.dump(
                episode=live.episode,
                tick=state["tick"],
                posterior=live.predictor.posterior.tolist(),
                predicted=int(np.argmax(live.predictor.posterior)),
                confidence=0.0,
                alpha=0.0,
                status="over",
            )
        )
        self.count("demos")
        log.info(
            "user=%s session=%s episode=%d over: %s at_goal=%s ticks=%d",
            live.user,
            live.session,
            live.episode,
            outcome,
            at_goal,
            live.ticks,
        )

    def _publish_demo(self, key: str, header: dict, recording: Recording) -> None:
        """Encode a demo column by column on its own thread: one json.dumps of a long
        episode holds the GIL for ~10 ms, which every other session's input would wait out."""
        try:
            parts = [DEMO.dump(**header)[:-1]]
            for name, values in recording.message().items():
                parts.append(b',"' + name.encode() + b'":' + dumps(values))
            self.session.put(
                key, b"".join(parts) + b"}", congestion_control=zenoh.CongestionControl.BLOCK
            )
        except Exception:
            self.count("refused.internal")
            log.exception("demo on %s could not be published", key)

    # --- the robot coming and going ---------------------------------------------------------

    def _on_robot_alive(self, sample: zenoh.Sample) -> None:
        name = str(sample.key_expr)
        if sample.kind == zenoh.SampleKind.DELETE:
            self.robots.discard(name)
            if not self.robots:
                self._robot_lost()
        else:
            was_lost = not self.robots
            self.robots.add(name)
            if was_lost and any(s.robot_lost for s in self.sessions.values()):
                self.workers.submit(self._resume_all)

    def _on_learner_alive(self, sample: zenoh.Sample) -> None:
        if sample.kind == zenoh.SampleKind.DELETE:
            self.learners.discard(str(sample.key_expr))
        else:
            self.learners.add(str(sample.key_expr))

    def _robot_lost(self) -> None:
        level = logging.WARNING if self.sessions else logging.INFO
        log.log(level, "robot service lost: %d session(s) hold", len(self.sessions))
        for live in list(self.sessions.values()):
            with live.lock:
                live.robot_lost = True
                live.pending = None
            self.refuse(
                ProtocolError("unavailable", "the robot service is gone; the session holds"),
                keys.session_key(live.user, live.session, "state"),
                live.user,
                live.session,
            )
            live.belief_pub.put(
                BELIEF.dump(
                    episode=live.episode,
                    tick=live.state["tick"],
                    posterior=live.predictor.posterior.tolist(),
                    predicted=int(np.argmax(live.predictor.posterior)),
                    confidence=0.0,
                    alpha=0.0,
                    status="holding",
                )
            )

    def _resume_all(self) -> None:
        for live in list(self.sessions.values()):
            if not live.robot_lost:
                continue
            request = live.request
            try:
                opened = self._open_on_robot(
                    live.user, live.session, request, episode=live.episode, resume=live.state
                )
            except ProtocolError as error:
                log.warning(
                    "user=%s session=%s could not resume: %s", live.user, live.session, error
                )
                continue
            with live.lock:
                live.state, live.robot_lost, live.last_input = opened["state"], False, None
                resend = live.clock == "sim" and live.last_command_tick == live.state["tick"]
                if resend and live.last_command is not None:
                    live.command_pub.put(live.last_command)
            self.count("resumed")
            log.info(
                "user=%s session=%s resumed at tick %d", live.user, live.session, live.state["tick"]
            )

    def stats(self) -> dict:
        out = super().stats()
        out["sessions"] = [f"{u}/{s}" for u, s in list(self.sessions)]
        out["robots"] = sorted(self.robots)
        return out

    def close(self) -> None:
        try:
            for handle in [*self._subs, *self._queryables]:
                handle.undeclare()
            if self._pool is not None:  # first: it dies with the query thread that started it
                self._pool.shutdown(wait=True, cancel_futures=True)
            self.workers.shutdown(wait=True, cancel_futures=True)
            self.demo_writer.shutdown(wait=True)
        finally:
            super().close()


def serve(config: zenoh.Config, stop: threading.Event | None = None) -> None:
    stop = stop or threading.Event()
    sys.setswitchinterval(0.0005)  # a demo being encoded must not hold inputs up for 5 ms
    with AssistService(config) as assist:
        log.info("service=assist instance=%s up", assist.instance)
        while not stop.wait(0.2):
            pass
