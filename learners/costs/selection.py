"""Serve the predictor the evidence favours: learning must never make a user's prediction
worse.

Three candidates for a user's goal predictor:

    learned           the user's learned weights, cost-to-go along the cheapest clear route
    default_routes    the default weights (path length) along the same routes
    default_straight  the default weights along straight lines (what a new user gets)

Each demo the user gives is scored, before it is learned from (prequentially), under every
candidate as it stands then: the mean over its ticks of log P(the goal the user took), the
predictor replayed on the user's own input. The served candidate changes only on evidence:
to the candidate whose mean paired gain over the served one, on the last WINDOW scored demos
(at least MIN_PAIRS), has a one-sided 95% lower bound above zero (the highest such mean, if
several). Demos the rejection rule dropped are not scored: the robot bent them.

Why the log-likelihood and not the fraction of ticks right: it is a proper score, and it is
graded where the fraction is not: a predictor sure of the wrong goal loses more than one
unsure of the right one gains, so candidates that differ differ on every demo, and the
interval parts after fewer demos (`assist bench learning`: with the fraction, 5 demos did not
tell direct users that routes beat straight lines; with log P they do, docs/science.md).

The replay (learners/intent/replay.py) steps STRIDE ticks at a time (the user's input summed over
them), a fourth of the cost of a full replay; the candidates share its route geometry.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from learners.base.scene import Scene
from learners.intent.features import DEFAULT_WEIGHTS
from learners.intent.replay import EpisodeReplay

CANDIDATES = ("learned", "default_routes", "default_straight")
START = "default_straight"
WINDOW = 10
MIN_PAIRS = 3
Z_ONE_SIDED_95 = 1.645
STRIDE = 4
SCORE = "mean_log_p"  # what a demo's score is (selections kept before it held accuracies)
FLOOR = 1e-12  # a probability of 0 counts as this in the log


def served_weights(params: dict) -> tuple[np.ndarray, bool]:
    """What a model version says to predict with: (weights, along routes), from its params'
    learned `weights` and the candidate `served` (versions made before the choice was kept
    serve their learned weights)."""
    served = params.get("served", "learned")
    if served not in CANDIDATES:
        raise ValueError(f"unknown served candidate {served!r}")
    if served == "learned":
        return np.asarray(params["weights"], dtype=float), True
    return DEFAULT_WEIGHTS.copy(), served == "default_routes"


@dataclass
class Selection:
    """Which candidate a user is served, and the recent evidence for each."""

    served: str = START
    scores: dict[str, list[float]] = field(default_factory=lambda: {c: [] for c in CANDIDATES})

    def add(self, demo_scores: dict[str, float]) -> None:
        """One more demo's scores (a score per candidate): kept for the last WINDOW demos;
        then switch if the evidence says so."""
        for name in CANDIDATES:
            value = float(demo_scores[name])
            if not (math.isfinite(value) and value <= 0.0):
                raise ValueError(f"a score is a mean log-probability (<= 0), got {name}={value}")
            self.scores[name] = [*self.scores[name], value][-WINDOW:]
        best, best_mean = None, 0.0
        for name, (mean, low) in self.gains().items():
            if low > 0.0 and mean > best_mean:
                best, best_mean = name, mean
        if best is not None:
            self.served = best

    def gains(self) -> dict[str, tuple[float, float]]:
        """Each other candidate's mean paired gain over the served one and its one-sided 95%
        lower bound (-inf with fewer than MIN_PAIRS demos)."""
        served = np.array(self.scores[self.served])
        out = {}
        for name in CANDIDATES:
            if name == self.served:
                continue
            diff = np.array(self.scores[name]) - served
            if len(diff) < MIN_PAIRS:
                out[name] = (float(diff.mean()) if len(diff) else 0.0, -math.inf)
                continue
            spread = float(diff.std(ddof=1)) / math.sqrt(len(diff))
            out[name] = (float(diff.mean()), float(diff.mean()) - Z_ONE_SIDED_95 * spread)
        return out

    def as_dict(self) -> dict:
        """For a model version's metrics: the choice and its evidence."""
        gains = {
            name: {"mean": mean, "low": None if math.isinf(low) else low}
            for name, (mean, low) in self.gains().items()
        }
        return {
            "served": self.served,
            "score": SCORE,
            "scores": self.scores,
            "gain_over_served": gains,
        }

    @classmethod
    def from_dict(cls, body: dict | None) -> Selection:
        """A user's selection as a model version kept it. One kept before the score was the
        log-likelihood (accuracies) keeps its choice and starts its evidence afresh: the two
        scores do not mix."""
        if not body:
            return cls()
        if body["served"] not in CANDIDATES:
            raise ValueError(f"unknown served candidate {body['served']!r}")
        if body.get("score") != SCORE:
            return cls(body["served"])
        scores = {c: [float(v) for v in body["scores"].get(c, [])] for c in CANDIDATES}
        return cls(body["served"], scores)


def score_demo(demo: dict, scene: Scene, learned: np.ndarray) -> dict[str, float]:
    """A demo's score under each candidate, the learned weights as they were before it: the
    mean over its ticks of log P(the goal the user took), replayed STRIDE ticks at a time."""
    replay = EpisodeReplay(scene, demo, stride=STRIDE)
    routed = replay.posteriors(np.stack([np.asarray(learned, dtype=float), DEFAULT_WEIGHTS]))
    straight = replay.posteriors(DEFAULT_WEIGHTS[None], routes=False)[0]
    ticks, goal = replay.weights_per_step, demo["at_goal"]

    def mean_log_p(belief: np.ndarray) -> float:
        return float(ticks @ np.log(np.maximum(belief[:, goal], FLOOR)) / ticks.sum())

    return {
        "learned": mean_log_p(routed[0]),
        "default_routes": mean_log_p(routed[1]),
        "default_straight": mean_log_p(straight),
    }
