"""The goal-learner service: each finished demonstration updates that user's cost weights;
and the store's one writer (demos, model versions, session records).

    assist serve goal-learner --db ~/.local/share/assist/assist.db

On `<user>/<session>/demo`: validate, store the demo, weigh it by the rejection rule, give it
to the user's max-margin learner, re-solve, and store the weights as a new model version,
announced on `<user>/model/updated` (the learning itself is learners/goal_learning.py).
`<user>/model/current` and `<user>/model/history` answer from the store, so a user's next
session, in any process, starts from the last stored model. A user's learner is rebuilt
from their stored demos the first time they are seen, so a restarted service goes on where
it was. On `<user>/<session>/record`: the session's record (assist.session.record/1), kept
in the store's sessions table.
"""

from __future__ import annotations

import logging
import queue
import threading
import time

import numpy as np
import zenoh

from learners.features import FEATURE_NAMES
from learners.goal_learning import add_demo, demo_weight, learned_weights, new_learner
from learners.maxmargin import MaxMarginLearner
from learners.scene import Scene
from protocols import keys
from protocols.messages import DEMO, GOAL_WEIGHTS, MODEL, MODEL_HISTORY, SESSION_RECORD
from protocols.schema import ProtocolError
from services.node import ServiceNode
from services.store import Store, StoreError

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


def _add(learner: MaxMarginLearner, demo: dict, weight: float) -> None:
    scene = Scene.from_dict(demo["scene"])
    goal = scene.goal_set().goals[demo["at_goal"]]
    add_demo(learner, goal, scene.obstacles, demo["position"], demo["orientation"], weight)


class GoalLearnerService(ServiceNode):
    """Owns each user's learner and the store's writing connection (one worker thread
    takes demos and session records in the order they came).

    Subscribes to every session's `demo` and `record`. Answers `<user>/model/current` and
    `<user>/model/history` from the store. Publishes `<user>/model/updated` and the
    sessions' `error`."""

    def __init__(self, config: zenoh.Config, db: str | None = None):
        super().__init__("goal-learner", config)
        self.db = db
        self.learners: dict[str, MaxMarginLearner] = {}
        self.update_ms: list[float] = []
        self._inbox: queue.Queue = queue.Queue()
        self._reader = threading.local()
        self._worker = threading.Thread(target=self._work, name="learner", daemon=True)
        self._worker.start()
        self._subscribers = [
            self.zenoh.declare_subscriber(keys.every_session(topic), self._inbox.put)
            for topic in ("demo", "record")
        ]
        self._queryable = self.zenoh.declare_queryable(
            keys.EVERY_MODEL_QUERY, self.query_guard(self._model_reply)
        )
        self.announce()

    # --- demos and records, in order on the worker thread (it owns the writing connection) -

    def _work(self) -> None:
        store = Store(self.db)
        handle = self.guard(lambda sample: self._take(store, sample))
        try:
            while (sample := self._inbox.get()) is not None:
                handle(sample)
        finally:
            store.close()

    def _take(self, store: Store, sample: zenoh.Sample) -> None:
        key = str(sample.key_expr)
        try:
            if key.endswith("/record"):
                record = SESSION_RECORD.parse(sample.payload.to_bytes())
                _from_its_sender(record, key)
                store.record_session(record)
                self.count("records")
            else:
                self._learn(store, key, sample.payload.to_bytes())
        except (StoreError, ValueError) as exc:
            if isinstance(exc, ProtocolError):
                raise
            raise ProtocolError("out_of_range", str(exc)) from None

    def _learn(self, store: Store, key: str, payload: bytes) -> None:
        demo = DEMO.parse(payload)
        check_demo(demo)
        _from_its_sender(demo, key)
        user = demo["user"]
        weight, reason = demo_weight(
            demo["outcome"], demo["at_goal"], demo["posterior"], demo["alpha"]
        )
        started = time.perf_counter()
        learner = self._learner(store, user)
        if weight > 0:
            _add(learner, demo, weight)
            learner.fit()
        weights = learned_weights(learner)
        elapsed_ms = (time.perf_counter() - started) * 1e3
        store.add_demo(demo, weight=weight, reason=reason)
        self.count("demos")
        if weight == 0:
            log.info(
                "user=%s session=%s episode=%d not learned from: %s",
                user,
                demo["session"],
                demo["episode"],
                reason,
            )
            return
        params = {"weights": weights.tolist(), "features": list(FEATURE_NAMES)}
        metrics = {
            "demos": learner.demos_seen,
            "objective": learner.objective,
            "update_ms": elapsed_ms,
        }
        version = store.save_model(user, KIND, params, metrics)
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
            np.round(weights, 3).tolist(),
        )

    def _learner(self, store: Store, user: str) -> MaxMarginLearner:
        """The user's learner, rebuilt from their stored demos the first time."""
        learner = self.learners.get(user)
        if learner is None:
            learner = self.learners[user] = new_learner()
            if user in store.users():
                for demo in store.demos(user):
                    if demo["weight"] > 0 and demo["scene"]:
                        _add(learner, demo, demo["weight"])
                if learner.demos_seen:
                    learner.fit()
        return learner

    # --- model queries, from the store (a reading connection per thread) -------------------

    def _store(self) -> Store:
        store = getattr(self._reader, "store", None)
        if store is None:
            store = self._reader.store = Store(self.db)
        return store

    def _model_reply(self, key: str, payload: bytes) -> bytes:
        user, what = keys.parse_model_key(key)
        store = self._store()
        if user not in store.users():
            raise ProtocolError("unknown_user", f"nothing is stored for user {user!r}")
        try:
            if what == "current":
                return MODEL.dump(**store.model(user, KIND))
            return MODEL_HISTORY.dump(user=user, models=store.history(user, KIND))
        except StoreError as exc:
            raise ProtocolError("unknown_user", str(exc)) from None

    def stats(self) -> dict:
        out = super().stats()
        out["users"] = sorted(self.learners)
        out["update_ms_p50"] = float(np.median(self.update_ms)) if self.update_ms else None
        return out

    def close(self) -> None:
        try:
            for subscriber in self._subscribers:
                subscriber.undeclare()
            self._queryable.undeclare()
            self._inbox.put(None)
            self._worker.join(timeout=5)
        finally:
            super().close()


def serve(config: zenoh.Config, stop: threading.Event | None = None, db: str | None = None) -> None:
    stop = stop or threading.Event()
    with GoalLearnerService(config, db) as learner:
        log.info("service=goal-learner instance=%s up db=%s", learner.instance, db)
        while not stop.wait(0.2):
            pass
