"""The goal-learner service: each finished demonstration updates that user's cost weights
and is scored for the user's feedback; and the store's one writer (demos, model versions,
feedback, session records).

    assist serve goal-learner --db ~/.local/share/assist/assist.db

A demo is delivered as a query on `@learner/<user>/<session>/demo` (an assist.demo/1 body):
validate it, weigh it by the rejection rule, give it to the user's max-margin learner,
re-solve, store the demo and the weights' new model version in one transaction, announce the
version on `<user>/model/updated`, and only then reply assist.demo.ack/1 (the learning
itself is learners/goal_learning.py). A demo id already stored is acknowledged as a
duplicate and not learned from again, so its sender re-sends a demo until it is
acknowledged: no reply means try again later, an error reply that it was refused.
`<user>/model/current` and `<user>/model/history` answer from the store, so a user's next
session, in any process, starts from the last stored model. A user's learner is rebuilt
from their stored demos the first time they are seen, so a restarted service goes on where
it was. On `<user>/<session>/record`: the session's record (assist.session.record/1), kept
in the store's sessions table.

Feedback lives here because every demo comes here and the user's record (their best and
trend) is in the store this service writes: for a demo that ended at a goal, the feedback
(learners/coaching.py: the episode's transparency under the predictor that assisted and
under the default one, what misled the prediction, a tip) is stored with the demo in its
transaction and published on `<user>/<session>/feedback` before the ack (so before the next
episode, which waits for the ack's model); `<user>/feedback/history` answers a user's
reports from the store, `<user>/feedback/record` the predictor's track record with the user
(learners/adaptive.py, from the same reports), which `adaptive` arbitration reads.

The service takes the store's writer lock before it announces itself; with another learner
on the file it refuses to start and says which (exit 1). If its worker dies (the store
failing), it withdraws its liveliness token at once and `serve` exits 1, so its supervisor
starts it again; the demo it was on is left unanswered, to be re-sent.
"""

from __future__ import annotations

import contextlib
import dataclasses
import logging
import queue
import sqlite3
import threading
import time

import numpy as np
import zenoh

from learners.adaptive import record_of
from learners.coaching import episode_feedback
from learners.features import DEFAULT_WEIGHTS
from learners.goal_learning import OnlineLearning, predictor_for
from learners.scene import Scene
from learners.selection import Selection, served_weights
from protocols import keys
from protocols.messages import (
    DEMO,
    DEMO_ACK,
    FEEDBACK,
    FEEDBACK_HISTORY,
    GOAL_WEIGHTS,
    MODEL,
    RECORD,
    SESSION_RECORD,
    timestamp,
)
from protocols.schema import ProtocolError
from services.node import ServiceNode, shown
from services.store import Store, StoreError, model_reply

log = logging.getLogger("assist.goal_learner")
KIND = GOAL_WEIGHTS


def check_demo(demo: dict) -> None:
    """What the schema cannot say: a trajectory to learn from, and a goal in its scene."""
    if demo["ticks"] < 2:
        raise ProtocolError("out_of_range", f"a demo of {demo['ticks']} ticks has no trajectory")
    goals = len(demo["scene"]["objects"])
    if demo["at_goal"] is not None and not 0 <= demo["at_goal"] < goals:
        raise ProtocolError(
            "out_of_range", f"at_goal {demo['at_goal']} is not one of the scene's {goals} goals"
        )
    if len(demo["goals"]) != goals:
        raise ProtocolError("wrong_schema", "the demo's goals and its scene's objects differ")


def _from_its_sender(message: dict, key: str) -> None:
    user, session, _ = keys.parse_session_key(key)
    if (message["user"], message["session"]) != (user, session):
        raise ProtocolError("wrong_schema", "the message's user/session differ from its key")


class StoreFailed(BaseException):
    """The store failed under the worker: not the message's fault, so it is not refused
    (no reply: its sender sends it again) and the worker ends. A BaseException, so that
    the guards, which refuse any Exception, let it through."""


@contextlib.contextmanager
def _refusals():
    """What the store refuses, as the protocol error its sender gets; the store itself
    failing, as StoreFailed."""
    try:
        yield
    except ProtocolError:
        raise
    except ValueError as exc:  # StoreError among them
        raise ProtocolError("out_of_range", str(exc)) from None
    except sqlite3.Error as exc:
        raise StoreFailed(f"the store failed: {exc}") from exc


class GoalLearnerService(ServiceNode):
    """Owns each user's learner and the store's writing connection (one worker thread
    takes demos and session records in the order they came).

    Answers `@learner/<user>/<session>/demo` (once the demo is stored), `<user>/model/current`
    and `<user>/model/history`. Subscribes to every session's `record`. Publishes
    `<user>/model/updated` and the sessions' `error`. Raises StoreLocked (before any Zenoh
    session is opened) when another writer holds the store; `dead` is set if the worker
    dies."""

    def __init__(self, config: zenoh.Config, db: str | None = None):
        self.db = db
        self.learners: dict[str, OnlineLearning] = {}  # each user's weights and served choice
        self.update_ms: list[float] = []
        self.dead = threading.Event()
        self._stopping = threading.Event()
        self._inbox: queue.Queue = queue.Queue()
        self._reader = threading.local()
        opened: queue.Queue[BaseException | None] = queue.Queue()
        self._worker = threading.Thread(
            target=self._work, args=(opened,), name="learner", daemon=True
        )
        self._worker.start()
        if (failure := opened.get()) is not None:
            raise failure
        try:
            super().__init__("goal-learner", config)
        except BaseException:
            self._inbox.put(None)
            raise
        self._records = self.zenoh.declare_subscriber(keys.every_session("record"), self._inbox.put)
        self._demos = self.zenoh.declare_queryable(keys.EVERY_LEARNER_DEMO, self._inbox.put)
        self._models = self.zenoh.declare_queryable(
            keys.EVERY_MODEL_QUERY, self.query_guard(self._model_reply)
        )
        self._feedback_queries = self.zenoh.declare_queryable(
            keys.EVERY_FEEDBACK_QUERY, self.query_guard(self._feedback_reply)
        )
        self.announce()

    # --- demos and records, in order on the worker thread (it owns the writing connection) -

    def _work(self, opened: queue.Queue) -> None:
        """Open the store as its writer (telling __init__ how that went), then take the
        inbox in order until None; anything escaping ends the service (`_die`)."""
        try:
            store = Store(self.db, writer=True)  # the connection is this thread's
        except BaseException as exc:
            opened.put(exc)
            return
        opened.put(None)
        try:
            while (item := self._inbox.get()) is not None:
                if self._stopping.is_set() and isinstance(item, zenoh.Query):
                    item.drop()  # unanswered: its sender re-sends it to the next learner
                    continue
                self._handle(store, item)
        except BaseException:
            log.exception("service=goal-learner instance=%s worker died", self.instance)
            self._die()
        finally:
            store.close()

    def _die(self) -> None:
        """Withdraw the liveliness token now (nobody should count on this learner any
        more) and tell `serve` to exit."""
        with self._lock:
            token, self._token = self._token, None
        if token is not None:
            token.undeclare()
        self.dead.set()

    def _handle(self, store: Store, item: zenoh.Query | zenoh.Sample) -> None:
        """A demo (a query, answered) or a session record (a sample), refused the way every
        service refuses; StoreFailed goes through."""
        if isinstance(item, zenoh.Query):
            self.answer(item, lambda key, payload: self._deliver(store, key, payload))
            return
        self.guard(lambda sample: self._record(store, sample))(item)

    def _record(self, store: Store, sample: zenoh.Sample) -> None:
        with _refusals():
            record = SESSION_RECORD.parse(sample.payload.to_bytes())
            _from_its_sender(record, str(sample.key_expr))
            store.record_session(record)
        self.count("records")

    def _deliver(self, store: Store, key: str, payload: bytes) -> bytes:
        """The ack of a demo, sent once it is stored (or was before: not learned again)."""
        with _refusals():
            user, session = keys.parse_learner_demo_key(key)
            demo = DEMO.parse(payload)
            check_demo(demo)
            if (demo["user"], demo["session"]) != (user, session):
                raise ProtocolError("wrong_schema", "the demo's user/session differ from its key")
            duplicate = store.has_demo(demo["demo_id"])
            version = None if duplicate else self._learn(store, demo)
        if duplicate:
            self.count("duplicates")
            log.info(
                "user=%s session=%s demo=%s stored before: acknowledged, not learned again",
                user,
                session,
                shown(demo["demo_id"]),
            )
        return DEMO_ACK.dump(demo_id=demo["demo_id"], duplicate=duplicate, version=version)

    def _learn(self, store: Store, demo: dict) -> int | None:
        """Learn from a new demo; store it with the version it made (None: not learned
        from) in one transaction, and announce the version."""
        user = demo["user"]
        started = time.perf_counter()
        try:
            learning = self._learning(store, user)
            step = learning.step(demo, Scene.from_dict(demo["scene"]))
            elapsed_ms = (time.perf_counter() - started) * 1e3
            model = None
            if step.weight > 0:
                metrics = {**learning.metrics(), "update_ms": elapsed_ms}
                model = (KIND, learning.params(), metrics)
            feedback = self._feedback(store, demo)
            _, version = store.add_demo(
                demo, weight=step.weight, reason=step.reason, model=model, feedback=feedback
            )
        except BaseException:
            self.learners.pop(user, None)  # it may hold a demo the store has not: rebuild it
            raise
        self.count("demos")
        if feedback is not None:
            self.zenoh.put(
                keys.session_key(user, demo["session"], "feedback"), FEEDBACK.dump(**feedback)
            )
            self.count("feedback")
        if version is None:
            log.info(
                "user=%s session=%s episode=%d not learned from: %s",
                user,
                demo["session"],
                demo["episode"],
                step.reason,
            )
            return None
        self.update_ms.append(elapsed_ms)
        self.zenoh.put(
            keys.model_key(user, "updated"), MODEL.dump(**store.model(user, KIND, version))
        )
        log.info(
            "user=%s session=%s episode=%d model v%d in %.1f ms: %s",
            user,
            demo["session"],
            demo["episode"],
            version,
            elapsed_ms,
            np.round(step.weights, 3).tolist(),
        )
        return version

    def _feedback(self, store: Store, demo: dict) -> dict | None:
        """The episode's feedback (learners/coaching.py), for an episode that ended at a
        goal (the one taken is its true goal); None otherwise, or if it cannot be made (a
        fault here must not cost the demo: it is logged and counted)."""
        if demo["at_goal"] is None:
            return None
        user = demo["user"]
        try:
            scene = Scene.from_dict(demo["scene"])
            weights, learned = DEFAULT_WEIGHTS, False
            if demo["model_version"] is not None:
                with contextlib.suppress(StoreError):
                    model = store.model(user, KIND, demo["model_version"])
                    weights, learned = served_weights(model["params"])
            history = store.reference_settled(user)
            body = episode_feedback(
                demo,
                demo["at_goal"],
                predictor_for(scene, weights, learned),
                predictor_for(scene, DEFAULT_WEIGHTS, learned=False),
                history,
                scene.obstacles,
            )
            ids = {
                "user": user,
                "session": demo["session"],
                "episode": demo["episode"],
                "demo_id": demo["demo_id"],
                "created_at": timestamp(),
            }
            return FEEDBACK.parse(FEEDBACK.dump(**body, **ids))  # as a client will read it
        except (ValueError, KeyError, IndexError):
            log.exception(
                "user=%s session=%s episode=%d no feedback made",
                user,
                demo["session"],
                demo["episode"],
            )
            self.count("feedback.failed")
            return None

    def _learning(self, store: Store, user: str) -> OnlineLearning:
        """The user's learning, rebuilt from their stored demos (with the weights the store
        gave them) and the selection's evidence as their last version kept it, the first
        time they are seen."""
        learning = self.learners.get(user)
        if learning is None:
            selection = Selection()
            if user in store.users():
                versions = store.history(user, KIND)
                if versions:
                    selection = Selection.from_dict(versions[-1]["metrics"].get("selection"))
            learning = self.learners[user] = OnlineLearning(selection)
            if user in store.users():
                for demo in store.demos(user):
                    if demo["weight"] > 0 and demo["scene"]:
                        scene = Scene.from_dict(demo["scene"])
                        learning.absorb(demo, scene, demo["weight"])
                learning.fit()
        return learning

    # --- model queries, from the store (a reading connection per thread) -------------------

    def _store(self) -> Store:
        store = getattr(self._reader, "store", None)
        if store is None:
            store = self._reader.store = Store(self.db)
        return store

    def _model_reply(self, key: str, payload: bytes) -> bytes:
        user, what = keys.parse_model_key(key)
        return model_reply(self._store(), user, KIND, what)

    def _feedback_reply(self, key: str, payload: bytes) -> bytes:
        """A user's reports (`history`; unknown_user for one the store does not know), or
        the predictor's record with them (`record`: a new user's is the neutral prior)."""
        user, what = keys.parse_feedback_key(key)
        store = self._store()
        if what == "record":
            record = record_of([r["live"] for r in store.feedback(user)])
            return RECORD.dump(user=user, **dataclasses.asdict(record), trust=record.trust)
        if user not in store.users():
            raise ProtocolError("unknown_user", f"no user {user!r} in the store")
        return FEEDBACK_HISTORY.dump(user=user, reports=store.feedback(user))

    def stats(self) -> dict:
        out = super().stats()
        out["users"] = sorted(self.learners)
        out["update_ms_p50"] = float(np.median(self.update_ms)) if self.update_ms else None
        return out

    def close(self) -> None:
        """Stop answering, let the worker finish the message it is on (demos still queued
        go unanswered, to be re-sent), and close. A worker still busy after CLOSE_WAIT_S
        (a long history re-fitted) is left to the process's exit: the store's writes are
        transactions, and the demo it was on, unacknowledged, is sent again."""
        from services.node import CLOSE_WAIT_S

        self.closing = True
        try:
            self._records.undeclare()
            self._demos.undeclare()
            self._models.undeclare()
            self._feedback_queries.undeclare()
            self._stopping.set()
            self._inbox.put(None)
            self._worker.join(timeout=CLOSE_WAIT_S)
        finally:
            super().close()


def serve(config: zenoh.Config, stop: threading.Event | None = None, db: str | None = None) -> None:
    """Until `stop` (or Ctrl-C); SystemExit(1) when the store cannot be had (the reason is
    the last line logged) or the worker died, so a supervisor starts it again."""
    stop = stop or threading.Event()
    try:
        learner = GoalLearnerService(config, db)
    except (StoreError, sqlite3.Error, OSError) as exc:
        log.error("service=goal-learner refused to start: %s", exc)
        raise SystemExit(1) from None
    with learner:
        log.info("service=goal-learner instance=%s up db=%s", learner.instance, db)
        while not learner.dead.is_set() and not stop.wait(0.05):
            pass
    if learner.dead.is_set():
        log.error("service=goal-learner instance=%s exits: its worker died", learner.instance)
        raise SystemExit(1)
