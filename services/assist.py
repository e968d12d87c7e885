"""The assist service: sessions, and per session on every user input one assistance tick
(learners/assist/assistance.py: goal posterior -> arbitration -> the blended command to the robot).

    assist serve assist -l tcp/127.0.0.1:7452

A client starts a session on `<user>/@start`; the service has the robot open a world, and
answers with the session's keys, its scene and the first state. Each input on
`<user>/<session>/input` is one tick of the session's Assistant, whose P is the session's
policy (sim/policies.py: the straight line, or the optimiser's plan, made inline on the
simulated clock and in a planner process on the real clock, services/planner.py); the
command goes to the robot, the belief to the user, the tick into the episode's recording.
Closing the gripper ends the episode; its demonstration goes into the service's outbox
(services/outbox.py), is published on `demo` for the session's user, and is delivered to
the goal-learner on `@learner/<user>/<session>/demo` until it acknowledges it. A running
episode's rows are journalled in the outbox, so a demo survives this service's death (sent
as `cut_short` by the next one). If the robot service disappears (liveliness), sessions hold
and tell their users; when it is back, they are reopened where the arm was and go on.

A session's inputs and its `episode` and `end` queries are handled in the order the client
sent them: inputs carry `seq`, a query names the last one sent in `after`, and waits for it.
A session lives while its client's lease (liveliness token) does, or, for a client that holds
none, until IDLE_S passes without an input or a query.

Several assist services may share the users: each user's sessions have one owner, which
alone acts on them, and a gone owner's sessions are taken over by the next one
(services/owners.py; `_adopt`).
"""

from __future__ import annotations

import contextlib
import logging
import secrets
import sys
import threading
import time
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import asdict, replace

import numpy as np
import zenoh

from learners.assist.adaptive import adaptive_arbitration, task_difficulty
from learners.assist.arbitration import ADAPTIVE, Arbitration, arbitration_from_spec, check_spec
from learners.assist.assistance import Assistant
from learners.base.goals import GoalSet
from learners.base.scene import Scene
from learners.costs.goal_learning import predictor_for
from learners.intent.scripted import WrongPrediction, script_of
from protocols import keys
from protocols.messages import (
    EPISODE_START,
    EPISODE_STARTED,
    HANDOVER,
    INPUT,
    SESSION_END,
    SESSION_ENDED,
    SESSION_STARTED,
    STATE,
    SessionOptions,
    timestamp,
)
from protocols.schema import ProtocolError
from services.assist_session import CONTROL_HZ, INPUT_RATE_HZ, AssistSession, state_subscriber
from services.demo_courier import DemoCourier
from services.node import CLOSE_WAIT_S, ServiceNode, drain, shown
from services.outbox import Outbox
from services.outbox import default_path as default_outbox
from services.owners import Owners
from services.peer_models import PeerModels
from services.planner import BackgroundPlans, PlannerProcess
from services.robot_worlds import RobotWorlds
from sim.policies import p_policy, policy_in_use

log = logging.getLogger("assist.assist")
DEMO_PUBLISH_S = 5.0  # `end` answers once the last demo is out, or after this long
ORDER_WAIT_S = 2.0  # a query waits this long at most for the inputs sent before it
IDLE_S = 60.0  # a session whose client holds no lease ends after this long without a word
MAX_SESSIONS_PER_USER = 4  # live sessions one user may hold (a study's trial, a tab or two)
MAX_SESSIONS = 64  # live sessions in all: each holds a robot world (~70 MB) and a tick
LEARN_WAIT_S = 5.0  # the next episode waits this long at most for the last demo's model
# A gone instance's session is taken over once the robot too has seen the instance go: it
# refuses the adoption until then (`out_of_range`), and may see it later than this one did
# (up to Zenoh's 10 s lease, where the gone process's socket is not seen closing); asked
# again every ADOPT_RETRY_S for up to ADOPT_WAIT_S
ADOPT_WAIT_S = 12.0
ADOPT_RETRY_S = 0.05


def checked_arbitration(spec: str) -> str:
    """A spec a session may ask for (a member of the family, or adaptive), else out_of_range."""
    try:
        check_spec(spec)
    except ValueError as exc:
        raise ProtocolError("out_of_range", str(exc)) from None
    return spec


def scripted(trial: dict | None, goals: GoalSet) -> WrongPrediction | None:
    """The robot made wrong on purpose for a trial that says so (learners/intent/scripted.py);
    a trial the scene cannot run, out_of_range."""
    try:
        return script_of(trial, goals)
    except ValueError as exc:
        raise ProtocolError("out_of_range", f"trial: {exc}") from None


def check_quota(running: list[tuple[str, str]], user: str) -> None:
    """Room for one more session of `user` among the `running` (user, session) pairs."""
    if sum(u == user for u, _ in running) >= MAX_SESSIONS_PER_USER:
        raise ProtocolError(
            "over_quota", f"{MAX_SESSIONS_PER_USER} sessions of this user are running: end one"
        )
    if len(running) >= MAX_SESSIONS:
        raise ProtocolError("over_quota", f"{MAX_SESSIONS} sessions are running, the most")


class AssistService(ServiceNode):
    """Owns the users' sessions: each one's Assistant (predictor, arbitration, P), its
    episode's recording and its robot world's state.

    Subscribes to every session's `input`, its own sessions' `state`, and the robot's and
    the goal-learner's liveliness. Answers `<user>/@start`, `.../episode` and `.../end`.
    Publishes `.../command` (to the robot), `.../belief` (to the user), `.../demo` (one per
    episode), `.../record` (the session's record, at its start and end) and `.../error`.
    Asks the robot's `@robot/<user>/<session>/open|reset|close` and the goal-learner's
    `<user>/model/current`; delivers demos on `@learner/<user>/<session>/demo`. Follows the
    clients' leases (`@lease/<user>/<session>`)."""

    def __init__(self, config: zenoh.Config, outbox: str | None = None):
        self.outbox = Outbox(outbox or default_outbox())  # refuses a second service first
        super().__init__("assist", config)
        self.sessions: dict[tuple[str, str], AssistSession] = {}
        self.workers = ThreadPoolExecutor(4, thread_name_prefix="assist-query")
        self.leases: set[tuple[str, str]] = set()
        self.planner = PlannerProcess()
        self.robot = RobotWorlds(self.zenoh, self.instance)
        self.courier = DemoCourier(self, self.outbox, 1.0 / CONTROL_HZ)  # sends what it finds
        self.peer_models = PeerModels(self.zenoh, lambda: self.courier.learner_alive)
        self.handovers: dict[tuple[str, str], dict] = {}  # other instances' sessions
        self.adopting: set[tuple[str, str]] = set()  # theirs, being taken over by this one
        self.owners = Owners(self.zenoh, "assist", self.instance, self._on_instance_gone)
        liveliness = self.zenoh.liveliness()
        self._subs = [
            self.zenoh.declare_subscriber(keys.every_session("input"), self.guard(self._on_input)),
            self.zenoh.declare_subscriber(keys.EVERY_HANDOVER, self.guard(self._on_handover)),
            liveliness.declare_subscriber(
                keys.every_alive("robot"), self._on_robot_alive, history=True
            ),
            liveliness.declare_subscriber(
                keys.every_alive("goal-learner"), self.courier.on_learner_alive, history=True
            ),
            liveliness.declare_subscriber(keys.EVERY_LEASE, self._on_lease, history=True),
        ]
        self._queryables = [
            self.zenoh.declare_queryable(keys.START_ALL, self._deferred(self._start)),
            self.zenoh.declare_queryable(
                keys.every_session("episode"), self._deferred(self._next_episode)
            ),
            self.zenoh.declare_queryable(keys.every_session("end"), self._deferred(self._end)),
        ]
        self.announce()

    # --- queries, answered on worker threads (they wait on the robot) -----------------------

    def _deferred(self, handler):
        """A user's query, answered on a worker by its owner (services/owners.py); the
        other instances drop it unanswered."""

        def route(query: zenoh.Query) -> None:
            if not self.owners.mine(keys.user_chunk(str(query.key_expr))):
                with query:  # finalised: the asker waits for nobody
                    return
            self.workers.submit(self.answer, query, handler)

        return route

    def _start(self, key: str, payload: bytes) -> bytes:
        user = keys.parse_start_key(key)
        options = SessionOptions.parse(payload)
        checked_arbitration(options.arbitration)
        given = options.session
        name = keys.check_name("session", secrets.token_hex(16) if given is None else given)
        if (user, name) in self.sessions:
            raise ProtocolError("out_of_range", f"session {user}/{name} is already running")
        check_quota(list(self.sessions), user)
        self.owners.claim(user)
        # the state subscriber comes first, so the robot's first state cannot be missed
        state_sub = state_subscriber(
            self.zenoh, user, name, options.clock, self.guard(self._on_state)
        )
        try:
            opened = self.robot.open(user, name, options)
            try:
                live = self._new_session(user, name, options, opened, state_sub)
            except BaseException:
                self.robot.close(user, name)
                raise
        except BaseException:
            state_sub.undeclare()
            self._release_if_done(user)
            raise
        live.leased = (user, name) in self.leases
        self.sessions[(user, name)] = live
        self.courier.begin_episode(live)
        self.count("sessions")
        self._record(live)
        self._publish_handover(live)
        log.info(
            "user=%s session=%s started seed=%s difficulty=%s arbitration=%s clock=%s P=%s",
            user,
            name,
            options.seed,
            options.difficulty,
            shown(live.assistant.arbitration.name),
            options.clock,
            live.policy,
        )
        return SESSION_STARTED.dump(
            user=user,
            session=name,
            episode=0,
            keys=keys.session_keys(user, name),
            scene=opened["scene"],
            state=opened["state"],
            control_hz=CONTROL_HZ,
            arbitration=live.assistant.arbitration.name,
            clock=options.clock,
            model_version=live.model_version,
            policy=live.policy,
            observer_version=live.observer_version,
        )

    def _new_session(
        self, user, name, options: SessionOptions, opened: dict, state_sub
    ) -> AssistSession:
        scene = Scene.from_dict(opened["scene"])
        difficulty = task_difficulty(scene).value
        arbitration = self._arbitration(user, options.arbitration, difficulty)
        weights, version, routes = self.peer_models.weights(user)
        observer, observer_version = None, None
        if options.policy == "legible":
            observer, observer_version = self.peer_models.observer(user)
        planning = None
        if options.clock == "real":  # plans in the planner process, off the input path
            planning = lambda s, solver: BackgroundPlans(s, self.planner.executor(), solver)  # noqa: E731
        script = scripted(options.trial, scene.goal_set())  # before a P is made for nothing
        assistant = Assistant(
            predictor_for(scene, weights, learned=routes),
            arbitration,
            p_policy(options.policy, scene, planning, observer),
        )
        assistant.script = script
        return AssistSession(
            self.zenoh,
            user,
            name,
            options,
            scene,
            opened["scene"],
            assistant,
            opened["state"],
            state_sub,
            version,
            options.arbitration,
            timestamp(),
            policy_in_use(options.policy, observer),
            observer_version,
            difficulty,
        )

    def _arbitration(self, user: str, spec: str, difficulty: float) -> Arbitration:
        """The episode's arbitration: the member `spec` names, or for adaptive the one the
        task's difficulty and the predictor's record with the user call for."""
        if spec != ADAPTIVE:
            return arbitration_from_spec(spec)
        return adaptive_arbitration(difficulty, self.peer_models.record(user))

    def _live(self, key: str) -> AssistSession:
        user, session, _ = keys.parse_session_key(key)
        live = self.sessions.get((user, session))
        if live is None:
            if (user, session) in self.adopting:
                raise ProtocolError(
                    "unavailable",
                    f"session {user}/{session} is being taken over from an assist service "
                    "that went: what is sent meanwhile is dropped",
                )
            raise ProtocolError("unknown_session", f"no session {user}/{session}")
        live.last_activity = time.monotonic()
        return live

    def _in_order(self, live: AssistSession, after: int | None) -> None:
        """Wait (under live.lock) until the inputs the client sent before this query are
        handled, or ORDER_WAIT_S."""
        if not live.wait_for_inputs(after, ORDER_WAIT_S):
            self.count("order.gaps")
            log.warning(
                "user=%s session=%s inputs up to %d not seen in %.0f s (newest %d): going on",
                live.user,
                live.session,
                after,
                ORDER_WAIT_S,
                live.last_seq,
            )

    def _next_episode(self, key: str, payload: bytes) -> bytes:
        live = self._live(key)
        request = EPISODE_START.parse(payload)
        spec = checked_arbitration(request["arbitration"] or live.arbitration_spec)
        trial = request["trial"]
        script = scripted(trial, live.assistant.goals)
        with live.lock:
            self._in_order(live, request["after"])
            self._finish(live, "restarted")
            last_demo_acked = live.last_demo_acked
        if last_demo_acked is not None and self.courier.learner_alive:  # so it has its model
            last_demo_acked.wait(LEARN_WAIT_S)
        reply = self.robot.reset(live.user, live.session, live.episode + 1)
        weights, version, routes = self.peer_models.weights(live.user)
        arbitration = self._arbitration(live.user, spec, live.difficulty)  # the record now
        with live.lock:
            live.next_episode(reply["state"], spec, arbitration, weights, version, routes)
            live.trial, live.assistant.script = trial, script
            self.courier.begin_episode(live)
        self._publish_handover(live)
        log.info(
            "user=%s session=%s episode=%d arbitration=%s",
            live.user,
            live.session,
            live.episode,
            shown(arbitration.name),
        )
        return EPISODE_STARTED.dump(
            episode=live.episode,
            arbitration=arbitration.name,
            state=reply["state"],
            model_version=live.model_version,
        )

    def _end(self, key: str, payload: bytes) -> bytes:
        live = self._live(key)
        request = SESSION_END.parse(payload)
        self._close_session(live, request["after"])
        return SESSION_ENDED.dump(user=live.user, session=live.session, episodes=live.episode + 1)

    def _expire(self, live: AssistSession, why: str) -> None:
        """End a session nobody will end: its client is gone (its lease went, or it has
        been silent for IDLE_S). Its demo is saved as for `end`."""
        if self.sessions.get((live.user, live.session)) is not live:
            return
        log.info("user=%s session=%s expired: %s", live.user, live.session, why)
        self.count("expired")
        with contextlib.suppress(ProtocolError):  # ended meanwhile
            self._close_session(live, None)

    def _close_session(self, live: AssistSession, after: int | None) -> None:
        """Finish the running episode (its demo safely in the outbox), free the session's
        keys and its world in the robot, record its end."""
        with live.lock:
            self._in_order(live, after)
            published = self._finish(live, "ended")
            self.courier.session_ended(live)
        if self.sessions.pop((live.user, live.session), None) is not live:
            raise ProtocolError("unknown_session", f"session {live.user}/{live.session} ended")
        live.undeclare()
        self.zenoh.delete(keys.handover_key(live.user, live.session))
        self._release_if_done(live.user)
        for name, n in live.assistant.p_policy.counters().items():
            self.count(name, n)
        if published is not None:
            published.result(timeout=DEMO_PUBLISH_S)
        self._record(live, ended_at=timestamp())
        try:
            self.robot.close(live.user, live.session)
        except ProtocolError as error:  # the session is over for us either way
            log.warning("user=%s session=%s robot close: %s", live.user, live.session, error)
        log.info(
            "user=%s session=%s ended after %d episodes", live.user, live.session, live.episode + 1
        )

    def _record(self, live: AssistSession, ended_at: str | None = None) -> None:
        """The session's record for the store: at its start, and again at its end."""
        self.zenoh.put(
            keys.session_key(live.user, live.session, "record"),
            live.record_message(ended_at),
            congestion_control=zenoh.CongestionControl.BLOCK,
        )

    # --- more than one instance (services/owners.py) -----------------------------------------

    def _release_if_done(self, user: str) -> None:
        """The user's claim given up once none of their sessions is here."""
        if not any(u == user for u, _ in list(self.sessions)):
            self.owners.release(user)

    def _publish_handover(self, live: AssistSession) -> None:
        """What another instance needs to take the session over, for all of them."""
        start = {k: v for k, v in asdict(live.options).items() if v is not None}
        self.zenoh.put(
            keys.handover_key(live.user, live.session),
            HANDOVER.dump(
                owner=self.instance,
                start={**start, "session": live.session},
                episode=live.episode,
                arbitration=live.arbitration_spec,
                started_at=live.started_at,
            ),
            congestion_control=zenoh.CongestionControl.BLOCK,
        )

    def _on_handover(self, sample: zenoh.Sample) -> None:
        user_session = keys.parse_handover_key(str(sample.key_expr))
        if sample.kind == zenoh.SampleKind.DELETE:
            self.handovers.pop(user_session, None)
            return
        handover = HANDOVER.parse(sample.payload.to_bytes())
        if handover["owner"] != self.instance:
            self.handovers[user_session] = handover

    def _on_instance_gone(self, instance: str) -> None:
        for user_session, handover in list(self.handovers.items()):
            if handover["owner"] == instance and self.owners.mine(user_session[0]):
                self.adopting.add(user_session)
        self.workers.submit(self._adopt_all, instance)

    def _adopt_all(self, instance: str) -> None:
        """Take over the sessions of a gone instance whose users are now this one's."""
        for user_session, handover in list(self.handovers.items()):
            if handover["owner"] != instance:
                continue
            self.handovers.pop(user_session, None)
            if not self.owners.mine(user_session[0]) or self.closing:
                self.adopting.discard(user_session)
                continue
            try:
                self._adopt(*user_session, handover)
            except Exception as error:  # the session is lost; the others go on
                log.warning(
                    "user=%s session=%s could not be taken over from %s: %s",
                    *user_session,
                    shown(instance),
                    error,
                )
            finally:
                self.adopting.discard(user_session)

    def _adopt(self, user: str, session: str, handover: dict) -> None:
        """A session of a gone instance, taken over where its world is now: the robot's
        state, the running episode and its arbitration; the goal posterior starts afresh,
        and the episode's ticks before the handover are in the gone instance's outbox."""
        options = SessionOptions(**handover["start"])
        episode = handover["episode"]
        options = replace(
            options,
            arbitration=handover["arbitration"],
            trial=options.trial if episode == 0 else None,  # a later episode's is not known
        )
        self.owners.claim(user)
        state_sub = state_subscriber(
            self.zenoh, user, session, options.clock, self.guard(self._on_state)
        )
        try:
            opened = self._adopted_world(user, session)
            live = self._new_session(user, session, options, opened, state_sub)
        except BaseException:
            state_sub.undeclare()
            self._release_if_done(user)
            raise
        live.episode = opened["state"]["episode"]
        live.started_at = handover["started_at"]
        live.leased = (user, session) in self.leases
        self.sessions[(user, session)] = live
        self.courier.begin_episode(live)
        self.count("adopted")
        self._publish_handover(live)
        log.info(
            "user=%s session=%s taken over at episode %d tick %d",
            user,
            session,
            live.episode,
            live.state["tick"],
        )

    def _adopted_world(self, user: str, session: str) -> dict:
        """The robot's world of a gone instance's session, once the robot lets it go
        (ADOPT_WAIT_S)."""
        deadline = time.monotonic() + ADOPT_WAIT_S
        while True:
            try:
                return self.robot.adopt(user, session)
            except ProtocolError as error:  # the robot has yet to see the owner go
                if error.code != "out_of_range" or self.closing or time.monotonic() > deadline:
                    raise
            time.sleep(ADOPT_RETRY_S)

    # --- the per-input path -----------------------------------------------------------------

    def _on_input(self, sample: zenoh.Sample) -> None:
        key = str(sample.key_expr)
        if not self.owners.mine(keys.user_chunk(key)):
            return  # another instance's user (services/owners.py)
        live = self._live(key)
        if live.clock == "real" and not live.inputs.take():  # the simulated clock is lockstep:
            # one input a tick, as fast as the robot steps (others are out_of_order)
            raise ProtocolError("over_quota", f"more than {INPUT_RATE_HZ:.0f} inputs a second")
        message = INPUT.parse(sample.payload.to_bytes())
        seq = message["seq"]
        with live.lock:
            if seq is not None and seq <= live.barrier:
                self.count("stale_inputs")  # sent before the episode it would land in
                return
            held = False
            try:
                if live.over:
                    raise ProtocolError("episode_over", "the episode is over; query `episode`")
                if live.robot_lost:
                    raise ProtocolError("unavailable", "the robot service is gone; holding")
                if live.clock == "real":
                    error = live.take_newest_state()
                    if error is not None:  # the input goes on with the state before
                        self.refuse(
                            error,
                            keys.session_key(live.user, live.session, "state"),
                            live.user,
                            live.session,
                        )
                elif not live.for_this_tick(message):
                    held = True
                    return  # held until its state arrives
                self._assist(live, message)
            finally:
                if not held:
                    live.input_handled(seq)

    def _on_state(self, sample: zenoh.Sample) -> None:
        user, session = keys.sender_of(str(sample.key_expr))
        live = self.sessions.get((user, session))
        if live is None:
            return  # a session that ended moments ago
        state = STATE.parse(sample.payload.to_bytes())
        with live.lock:
            if state["episode"] != live.episode or state["tick"] < live.state["tick"]:
                return
            live.state = state
            pending = live.pending
            if pending is not None and pending["tick"] == state["tick"] and not live.over:
                live.pending = None
                try:
                    self._assist(live, pending)
                finally:
                    live.input_handled(pending["seq"])

    def _assist(self, live: AssistSession, message: dict) -> None:
        """One input's tick (under live.lock): a close ends the episode."""
        if message["close"]:
            self._finish(live, "closed")
            if live.clock == "real":
                live.command(np.zeros(6), close=True, sent_ns=message["sent_ns"])
            return
        live.tick(message)
        self.courier.tick_recorded(live)

    def _finish(self, live: AssistSession, outcome: str) -> Future | None:
        """End the running episode (under live.lock): publish its demonstration, if it has
        a tick (a demo of none has no trajectory); returns the publication under way."""
        if live.over:
            return None
        live.over = True
        live.belief_over("over")
        at_goal = live.goal_reached() if outcome == "closed" else None
        log.info(
            "user=%s session=%s episode=%d over: %s at_goal=%s ticks=%d",
            live.user,
            live.session,
            live.episode,
            outcome,
            at_goal,
            live.recording.ticks,
        )
        return self.courier.episode_over(live, outcome, at_goal)

    # --- the robot coming and going ---------------------------------------------------------

    def _on_robot_alive(self, sample: zenoh.Sample) -> None:
        if not self.robot.seen(sample):
            return
        if not self.robot.alive:
            self._robot_lost()
        elif any(s.robot_lost for s in self.sessions.values()):
            self.workers.submit(self._resume_all)

    # --- the clients' leases ----------------------------------------------------------------

    def _on_lease(self, sample: zenoh.Sample) -> None:
        try:
            user_session = keys.parse_lease_key(str(sample.key_expr))
        except ProtocolError:
            return  # a token of something else
        live = self.sessions.get(user_session)
        if sample.kind == zenoh.SampleKind.DELETE:
            self.leases.discard(user_session)
            if live is not None and live.leased:
                self.workers.submit(self._expire, live, "its client's lease went")
        else:
            self.leases.add(user_session)
            if live is not None:
                live.leased = True

    def expire_idle(self) -> None:
        """End the sessions of lease-less clients silent for IDLE_S (called now and then)."""
        now = time.monotonic()
        for live in list(self.sessions.values()):
            if not live.leased and now - live.last_activity > IDLE_S:
                live.last_activity = now  # one expiry under way is enough
                self.workers.submit(self._expire, live, f"no word for {IDLE_S:.0f} s")

    def _robot_lost(self) -> None:
        level = logging.WARNING if self.sessions else logging.INFO
        log.log(level, "robot service lost: %d session(s) hold", len(self.sessions))
        for live in list(self.sessions.values()):
            live.hold()
            self.refuse(
                ProtocolError("unavailable", "the robot service is gone; the session holds"),
                keys.session_key(live.user, live.session, "state"),
                live.user,
                live.session,
            )

    def _resume_all(self) -> None:
        for live in list(self.sessions.values()):
            if not live.robot_lost:
                continue
            try:
                opened = self.robot.open(
                    live.user, live.session, live.options, episode=live.episode, resume=live.state
                )
            except ProtocolError as error:
                log.warning(
                    "user=%s session=%s could not resume: %s", live.user, live.session, error
                )
                continue
            live.resume(opened["state"])
            self.count("resumed")
            log.info(
                "user=%s session=%s resumed at tick %d", live.user, live.session, live.state["tick"]
            )

    def stats(self) -> dict:
        out = super().stats()
        out["sessions"] = [f"{u}/{s}" for u, s in list(self.sessions)]
        out["robots"] = sorted(self.robot.alive)
        out["instances"] = sorted(self.owners.instances)
        out["owned_users"] = self.owners.owned()
        out["outbox"] = self.outbox.counts()
        return out

    def close(self) -> None:
        self.closing = True  # queries still queued are answered `unavailable` at once
        deadline = time.monotonic() + CLOSE_WAIT_S
        try:
            for handle in [*self._subs, *self._queryables]:
                handle.undeclare()
            self.planner.shutdown()  # first: it dies with the query thread that started it
            drain(self.workers, deadline)  # queries in flight: until the deadline, no longer
            for live in list(self.sessions.values()):  # the next service sends them, cut short
                with live.lock:
                    self.courier.journal_the_rest(live)
            self.courier.stop(deadline)
            self.owners.close()
        finally:
            try:
                super().close()
            finally:
                self.outbox.close()


def serve(
    config: zenoh.Config, stop: threading.Event | None = None, outbox: str | None = None
) -> None:
    stop = stop or threading.Event()
    sys.setswitchinterval(0.0005)  # a demo being encoded must not hold inputs up for 5 ms
    with AssistService(config, outbox) as assist:
        log.info("service=assist instance=%s up outbox=%s", assist.instance, assist.outbox.path)
        while not stop.wait(0.2):
            assist.expire_idle()
