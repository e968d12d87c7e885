"""The goal-learner service: each finished demonstration updates that user's cost weights.

    assist serve goal-learner --db ~/.local/share/assist/assist.db

On `<user>/<session>/demo`: validate, store the demo, decide how much it may teach (the
rejection rule below), add its max-margin constraints (learners/maxmargin.py, candidates from
learners/candidates.py) to the user's learner, re-solve, and store the weights as a new
model version, announced on `<user>/model/updated`. `<user>/model/current` and
`<user>/model/history` answer from the store, so a user's next session, in any process,
starts from the last stored model. A user's learner is rebuilt from their stored demos the
first time they are seen, so a restarted service goes on where it was.

Learning while assisting (the rejection rule): a demo whose prediction was wrong while the
robot was leading (alpha >= 0.2) for more than a quarter of its ticks was bent by the robot
and is dropped (weight 0); between a tenth and a quarter it counts half. Demos that reached
no goal teach nothing (weight 0). The weight and its reason are stored with the demo.
"""

from __future__ import annotations

import logging
import queue
import threading
import time

import numpy as np
import zenoh

from learners.candidates import constraint_terms
from learners.features import DEFAULT_WEIGHTS, FEATURE_NAMES, N_FEATURES
from learners.maxmargin import MaxMarginLearner
from protocols import keys
from protocols.messages import DEMO, MODEL, MODEL_HISTORY
from protocols.schema import ProtocolError
from services.node import ServiceNode, reply_error, split_key
from services.store import Store, StoreError
from services.wire import scene_from_message
from sim.scenes import Scene

log = logging.getLogger("assist.learner")
KIND = "goal-weights"
LED_ALPHA = 0.2
DROP_ABOVE = 0.25
HALVE_ABOVE = 0.10
LOSS_SCALE = 5.0  # loss in metres x this: 2 cm apart costs about a 10 cm longer path


def demo_weight(demo: dict) -> tuple[float, str]:
    """How much a demo may teach, and why (the rejection rule in the module docstring)."""
    if demo["outcome"] != "closed" or demo["at_goal"] is None:
        return 0.0, "reached no goal"
    posterior = np.asarray(demo["posterior"], dtype=float)
    alpha = np.asarray(demo["alpha"], dtype=float)
    bent = float(np.mean((posterior.argmax(axis=1) != demo["at_goal"]) & (alpha >= LED_ALPHA)))
    if bent > DROP_ABOVE:
        return 0.0, f"wrong prediction while the robot led for {bent:.0%} of the demo"
    if bent > HALVE_ABOVE:
        return 0.5, f"wrong prediction while the robot led for {bent:.0%} of the demo"
    return 1.0, ""


def new_learner() -> MaxMarginLearner:
    """A user's learner before any demo: regularised toward the default weights, so that a
    first demo or two moves the weights only as far as they must (and no demo, not at all)."""
    return MaxMarginLearner(N_FEATURES, prior=DEFAULT_WEIGHTS)


def add_demo(
    learner: MaxMarginLearner,
    scene: Scene,
    positions: np.ndarray,
    orientations: np.ndarray,
    at_goal: int,
    weight: float,
) -> None:
    """Give a demo to `at_goal` in `scene` to the learner: its constraints against the clear
    routes (learners/candidates.py) to that goal's grasps, counting `weight`."""
    goal = scene.goal_set().goals[at_goal]
    features, candidates, losses = constraint_terms(
        positions, orientations, goal, loss_scale=LOSS_SCALE, obstacles=scene.obstacles
    )
    learner.add_demo(features, candidates, losses, weight)


def learned_weights(learner: MaxMarginLearner) -> np.ndarray:
    """What a model stores: the learner's weights in metres of path (path_scaled), or the
    default ones before any demo taught something."""
    if not np.any(learner.demo_weights > 0) or not np.any(learner.weights > 0):
        return DEFAULT_WEIGHTS.copy()
    return learner.path_scaled()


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


class GoalLearnerService(ServiceNode):
    def __init__(self, config: zenoh.Config, db: str | None = None):
        super().__init__("goal-learner", config)
        self.db = db
        self.learners: dict[str, MaxMarginLearner] = {}
        self.update_ms: list[float] = []
        self._inbox: queue.Queue = queue.Queue()
        self._reader = threading.local()
        self._worker = threading.Thread(target=self._work, name="learner", daemon=True)
        self._worker.start()
        self._subscriber = self.session.declare_subscriber(
            keys.all_sessions("demo"), lambda s: self._inbox.put(s)
        )
        self._queryable = self.session.declare_queryable(
            f"{keys.PREFIX}/*/model/*", self._on_model_query
        )
        self.announce()

    # --- demos, one at a time on the worker thread (it owns the writing connection) --------

    def _work(self) -> None:
        store = Store(self.db)
        try:
            while (sample := self._inbox.get()) is not None:
                self._learn(store, sample)
        finally:
            store.close()

    def _learn(self, store: Store, sample: zenoh.Sample) -> None:
        key = str(sample.key_expr)
        user, session = split_key(key)
        try:
            keys.parse_session_key(key)
            demo = DEMO.parse(sample.payload.to_bytes())
            check_demo(demo)
            if (demo["user"], demo["session"]) != (user, session):
                raise ProtocolError("wrong_schema", "the demo's user/session differ from its key")
            weight, reason = demo_weight(demo)
            started = time.perf_counter()
            learner = self._learner(store, user)
            if weight > 0:
                self._add(learner, demo, weight)
                learner.fit()
            weights = learned_weights(learner)
            elapsed_ms = (time.perf_counter() - started) * 1e3
            store.add_demo(demo, weight=weight, reason=reason)
            if weight > 0:
                version = store.save_model(
                    user,
                    KIND,
                    {"weights": weights.tolist(), "features": list(FEATURE_NAMES)},
                    {
                        "demos": learner.demos_seen,
                        "objective": learner.objective,
                        "update_ms": elapsed_ms,
                    },
                )
                self.update_ms.append(elapsed_ms)
                self.session.put(
                    keys.model_key(user, "updated"), MODEL.dump(**store.model(user, KIND, version))
                )
                log.info(
                    "user=%s session=%s episode=%d model v%d in %.1f ms: %s",
                    user,
                    session,
                    demo["episode"],
                    version,
                    elapsed_ms,
                    np.round(weights, 3).tolist(),
                )
            else:
                log.info(
                    "user=%s session=%s episode=%d not learned from: %s",
                    user,
                    session,
                    demo["episode"],
                    reason,
                )
            self.count("demos")
        except ProtocolError as error:
            self.refuse(error, key, user, session)
        except (StoreError, ValueError) as exc:
            self.refuse(ProtocolError("out_of_range", str(exc)), key, user, session)
        except Exception as exc:  # nothing stored changes: the model write is one transaction
            log.exception("demo on %s failed", key)
            self.refuse(ProtocolError("internal", str(exc)), key, user, session)

    def _learner(self, store: Store, user: str) -> MaxMarginLearner:
        """The user's learner, rebuilt from their stored demos the first time."""
        learner = self.learners.get(user)
        if learner is None:
            learner = self.learners[user] = new_learner()
            if user in store.users():
                for demo in store.demos(user):
                    if demo["weight"] > 0 and demo["scene"]:
                        self._add(learner, demo, demo["weight"])
                if learner.demos_seen:
                    learner.fit()
        return learner

    @staticmethod
    def _add(learner: MaxMarginLearner, demo: dict, weight: float) -> None:
        scene = scene_from_message(demo["scene"])
        add_demo(learner, scene, demo["position"], demo["orientation"], demo["at_goal"], weight)

    # --- model queries, from the store (a reading connection per thread) -------------------

    def _store(self) -> Store:
        store = getattr(self._reader, "store", None)
        if store is None:
            store = self._reader.store = Store(self.db)
        return store

    def _on_model_query(self, query: zenoh.Query) -> None:
        with query:
            try:
                user, what = keys.parse_model_key(str(query.key_expr))
                store = self._store()
                if user not in store.users():
                    raise ProtocolError("unknown_user", f"nothing is stored for user {user!r}")
                if what == "current":
                    body = MODEL.dump(**store.model(user, KIND))
                else:
                    body = MODEL_HISTORY.dump(user=user, models=store.history(user, KIND))
                query.reply(query.key_expr, body)
            except StoreError as exc:
                reply_error(query, ProtocolError("unknown_user", str(exc)), self.service)
            except ProtocolError as error:
                reply_error(query, error, self.service)

    def stats(self) -> dict:
        out = super().stats()
        out["users"] = sorted(self.learners)
        out["update_ms_p50"] = float(np.median(self.update_ms)) if self.update_ms else None
        return out

    def close(self) -> None:
        try:
            self._subscriber.undeclare()
            self._queryable.undeclare()
            self._inbox.put(None)
            self._worker.join(timeout=5)
        finally:
            super().close()


def serve(config: zenoh.Config, db: str | None = None, stop=None) -> None:
    stop = stop or threading.Event()
    with GoalLearnerService(config, db) as learner:
        log.info("service=goal-learner instance=%s up db=%s", learner.instance, db)
        while not stop.wait(0.2):
            pass
