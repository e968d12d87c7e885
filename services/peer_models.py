"""What the assist service asks other services of a user's models when a session or an
episode starts: the goal-learner's served weights and its track record of the predictor,
the legibility service's observer model. Each is asked within MODEL_TIMEOUT_S; without an
answer in time (or a usable one) the session goes on with the default, so a peer that is
down or slow never holds a session back for long.
"""

from __future__ import annotations

import logging
from collections.abc import Callable

import numpy as np
import zenoh

from learners.assist.adaptive import TrackRecord
from learners.costs.selection import served_weights
from learners.intent.features import DEFAULT_WEIGHTS, FEATURE_NAMES
from learners.legibility.cue_bank import BANK
from learners.legibility.observer import CUES, Theta
from protocols import keys
from protocols.messages import MODEL, RECORD
from protocols.schema import ProtocolError
from services.bus import query

log = logging.getLogger("assist.assist")  # the assist service's lines, as they were
MODEL_TIMEOUT_S = 1.0


class PeerModels:
    """The other services' models of a user, as the assist service's sessions use them.
    `learner_alive` says whether a goal-learner's liveliness token is seen: without one its
    queries are not even asked."""

    def __init__(self, zsession: zenoh.Session, learner_alive: Callable[[], bool]):
        self.zenoh = zsession
        self.learner_alive = learner_alive

    def record(self, user: str) -> TrackRecord:
        """How the predictor has done for the user, from the goal-learner; the neutral prior
        without a live learner or an answer in time."""
        if not self.learner_alive():
            return TrackRecord()
        try:
            reply = query(
                self.zenoh, keys.feedback_key(user, "record"), b"", RECORD, MODEL_TIMEOUT_S
            )
        except ProtocolError as error:
            log.warning("user=%s no track record: %s", user, error)
            return TrackRecord()
        return TrackRecord(
            reply["episodes"], reply["right"], reply["settled_at"], reply["confidently_wrong"]
        )

    def weights(self, user: str) -> tuple[np.ndarray, int | None, bool]:
        """What the user's current model version serves (learners/costs/selection.py): (weights,
        version, whether along routes); the default weights along straight lines when no
        learner is alive, nothing is learned yet, or no answer comes in time."""
        if not self.learner_alive():
            return DEFAULT_WEIGHTS, None, False
        try:
            model = query(self.zenoh, keys.model_key(user, "current"), b"", MODEL, MODEL_TIMEOUT_S)
        except ProtocolError as error:
            if error.code != "unknown_user":
                log.warning("user=%s no learned weights: %s", user, error)
            return DEFAULT_WEIGHTS, None, False
        if model["params"].get("features") != list(FEATURE_NAMES):  # learned on other features
            log.warning(
                "user=%s model v%s has other features: default weights", user, model["version"]
            )
            return DEFAULT_WEIGHTS, None, False
        try:
            weights, routes = served_weights(model["params"])
        except (KeyError, ValueError) as error:
            log.warning("user=%s model v%s unusable: %s", user, model["version"], error)
            return DEFAULT_WEIGHTS, None, False
        return weights, model["version"], routes

    def observer(self, user: str) -> tuple[Theta | None, int | None]:
        """The user's current observer model from the legibility service, or none (no
        service alive, no guesses yet, or no answer in time): the legible P needs one."""
        key = keys.observer_model_key(user, "current")
        try:
            model = query(self.zenoh, key, b"", MODEL, MODEL_TIMEOUT_S)
        except ProtocolError as error:
            if error.code != "unknown_user":
                log.warning("user=%s no observer model: %s", user, error)
            return None, None
        theta = observer_theta(model["params"])
        if theta is None:
            log.warning("user=%s observer model v%s unusable", user, model["version"])
            return None, None
        return theta, model["version"]


def observer_theta(params: dict) -> Theta | None:
    """What legible motion is made for, from an observer version's params: its posterior
    sample (rows of weights, beta, threshold), or its mean where it has none; None for
    anything else (the wrong number of cues, shapes that disagree, a NaN)."""
    try:
        if "sample" in params:  # a posterior sample: legible motion averages over it
            theta = Theta.of_rows(params["sample"])
        else:
            theta = Theta(
                np.asarray(params["weights"], dtype=float),
                np.asarray(params["beta"], dtype=float),
                np.asarray(params["threshold"], dtype=float),
            )
    except (KeyError, TypeError, ValueError, IndexError):
        return None
    if (
        theta.weights.ndim not in (1, 2)
        or theta.weights.shape[-1] not in (len(CUES), len(BANK))
        or theta.beta.shape != theta.weights.shape[:-1]
        or theta.threshold.shape != theta.beta.shape
        or not all(np.all(np.isfinite(a)) for a in (theta.weights, theta.beta, theta.threshold))
    ):
        return None
    return theta
