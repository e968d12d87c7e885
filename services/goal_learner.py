"""The goal-learner service: each finished demonstration updates that user's cost weights
and is scored for the user's feedback; and the store's one writer (demos, model versions,
feedback, session records).

    assist serve goal-learner --db ~/.local/share/assist/assist.db

A demo is delivered as a query on `@learner/<user>/<session>/demo` (an assist.demo/1 body):
validate it, weigh it by the rejection rule, give it to the user's max-margin learner,
re-solve, store the demo and the weights' new model version in one transaction, announce the
version on `<user>/model/updated`, and only then reply assist.demo.ack/1 (the learning
itself is learners/costs/goal_learning.py). A demo id already stored is acknowledged as a
duplicate and not learned from again, so its sender re-sends a demo until it is
acknowledged: no reply means try again later, an error reply that it was refused.
`<user>/model/current` and `<user>/model/history` answer from the store, so a user's next
session, in any process, starts from the last stored model. A user's learner is rebuilt
from their stored demos the first time they are seen, so a restarted service goes on where
it was. On `<user>/<session>/record`: the session's record (assist.session.record/1), kept
in the store's sessions table.

Feedback lives here because every demo comes here and the user's record (their best and
trend) is in the store this service writes: for a demo that ended at a goal, the feedback
(learners/training/coaching.py: the episode's transparency under the predictor that assisted and
under the default one, what misled the prediction, a tip) is stored with the demo in its
transaction and published on `<user>/<session>/feedback` before the ack (so before the next
episode, which waits for the ack's model); `<user>/feedback/history` answers a user's
reports from the store, `<user>/feedback/record` the predictor's track record with the user
(learners/assist/adaptive.py, from the same reports), which `adaptive` arbitration reads.

The service is a store worker (services/store_worker.py): it takes the store's writer lock
before it announces itself; with another learner on the file it refuses to start and says
which (exit 1). If its worker dies (the store failing), it withdraws its liveliness token at
once and `serve` exits 1, so its supervisor starts it again; the demo it was on is left
unanswered, to be re-sent.
"""

from __future__ import annotations

import contextlib
import dataclasses
import logging
import threading
import time

import numpy as np
import zenoh

from learners.assist.adaptive import record_of
from learners.assist.arbitration import check_demo_arbitration, check_spec
from learners.base.scene import Scene
from learners.costs.goal_learning import OnlineLearning, predictor_for
from learners.costs.selection import Selection, served_weights
from learners.intent.features import DEFAULT_WEIGHTS
from learners.training.coaching import episode_feedback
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
from protocols.sense import check_demo, check_session_record
from services.node import shown
from services.store import Store, StoreError
from services.store_worker import StoreWorker, serve_until_stopped

log = logging.getLogger("assist.goal_learner")
KIND = GOAL_WEIGHTS


def _from_its_sender(message: dict, key: str) -> None:
    user, session, _ = keys.parse_session_key(key)
    if (message["user"], message["session"]) != (user, session):
        raise ProtocolError("wrong_schema", "the message's user/session differ from its key")


def _their_version(store: Store, user: str, version: int) -> None:
    try:
        store.model(user, KIND, version)
    except StoreError:
        raise ProtocolError(
            "out_of_range", f"model_version {version} is not one of this user's models"
        ) from None


def _known_arbitration(spec: str, check) -> None:
    try:
        check(spec)
    except ValueError as exc:
        raise ProtocolError("out_of_range", f"arbitration: {exc}") from None


@contextlib.contextmanager
def _refusals():
    """What the store refuses, as the protocol error its sender gets (the store itself
    failing goes through: services/store_worker.py ends the worker)."""
    try:
        yield
    except ProtocolError:
        raise
    except ValueError as exc:  # StoreError among them
        raise ProtocolError("out_of_range", str(exc)) from None


class GoalLearnerService(StoreWorker):
    """Owns each user's learner and the store's writing connection of the role
    `goal-learner` (its worker takes demos and session records in the order they came).

    Answers `@learner/<user>/<session>/demo` (once the demo is stored), `<user>/model/current`
    and `<user>/model/history`, `<user>/feedback/history|record`. Subscribes to every
    session's `record`. Publishes `<user>/model/updated`, the sessions' `feedback` and
    `error`."""

    def __init__(self, config: zenoh.Config, db: str | None = None):
        self.learners: dict[str, OnlineLearning] = {}  # each user's weights and served choice
        self.update_ms: list[float] = []
        super().__init__("goal-learner", config, db)
        self._inbox_samples(keys.every_session("record"))
        self._inbox_queries(keys.EVERY_LEARNER_DEMO)
        self._quick_queries(keys.EVERY_MODEL_QUERY, self._model_reply)
        self._quick_queries(keys.EVERY_FEEDBACK_QUERY, self._feedback_reply)
        self.announce()

    # --- demos and records, in order on the worker thread (it owns the writing connection) -

    def take_sample(self, store: Store, sample: zenoh.Sample) -> None:
        """A session record, kept in the sessions table."""
        with _refusals():
            record = SESSION_RECORD.parse(sample.payload.to_bytes())
            _from_its_sender(record, str(sample.key_expr))
            check_session_record(record)
            _known_arbitration(record["arbitration"], check_spec)
            store.record_session(record)
        self.count("records")

    def take_query(self, store: Store, key: str, payload: bytes) -> bytes:
        """The ack of a demo, sent once it is stored (or was before: not learned again)."""
        with _refusals():
            user, session = keys.parse_learner_demo_key(key)
            demo = DEMO.parse(payload)
            if (demo["user"], demo["session"]) != (user, session):
                raise ProtocolError("wrong_schema", "the demo's user/session differ from its key")
            check_demo(demo)
            _known_arbitration(demo["arbitration"], check_demo_arbitration)
            if demo["model_version"] is not None:  # the version the session ran under: theirs
                _their_version(store, user, demo["model_version"])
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
        """The episode's feedback (learners/training/coaching.py), for an episode that ended at a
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

    # --- model and feedback queries, from the store (a reading connection per thread) ------

    def _model_reply(self, key: str, payload: bytes) -> bytes:
        user, what = keys.parse_model_key(key)
        return self._model_query(user, KIND, what)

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


def serve(config: zenoh.Config, stop: threading.Event | None = None, db: str | None = None) -> None:
    """Until `stop` (or Ctrl-C); SystemExit(1) when the store cannot be had (the reason is
    the last line logged) or the worker died, so a supervisor starts it again."""
    serve_until_stopped("goal-learner", lambda: GoalLearnerService(config, db), stop, db)
