"""Serve the predictor the evidence favours: learning must never make a user's prediction
worse.

Three candidates for a user's goal predictor:

    learned           the user's learned weights, cost-to-go along the cheapest clear route
    default_routes    the default weights (path length) along the same routes
    default_straight  the default weights along straight lines (what a new user gets)

Each demo the user gives is scored, before it is learned from (prequentially), under every
candidate as it stands then: the fraction of its ticks at which the predictor, replayed on the
user's own input, had the goal the user took on top. The served candidate changes only on
evidence: to the candidate whose mean paired gain over the served one, on the last WINDOW
scored demos (at least MIN_PAIRS), has a one-sided 95% lower bound above zero (the highest
such mean, if several). Demos the rejection rule dropped are not scored: the robot bent them.

The replay steps STRIDE ticks at a time (the user's input summed over them), a fourth of the
cost of a route predictor's full replay; the candidates are compared on the same replay.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from learners.features import DEFAULT_WEIGHTS
from learners.prediction import GoalPredictor
from learners.scene import Scene

CANDIDATES = ("learned", "default_routes", "default_straight")
START = "default_straight"
WINDOW = 10
MIN_PAIRS = 3
Z_ONE_SIDED_95 = 1.645
STRIDE = 4


def candidate_predictor(name: str, scene: Scene, learned: np.ndarray) -> GoalPredictor:
    """The predictor a candidate names, for a scene, given the user's learned weights."""
    if name not in CANDIDATES:
        raise ValueError(f"unknown candidate {name!r}; one of {CANDIDATES}")
    weights = learned if name == "learned" else DEFAULT_WEIGHTS
    obstacles = None if name == "default_straight" else scene.obstacles
    return GoalPredictor(scene.goal_set(), weights, obstacles=obstacles)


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


def demo_accuracy(predictor: GoalPredictor, demo: dict, stride: int = STRIDE) -> float:
    """The fraction of a demo's ticks the predictor, replayed on the user's input `stride`
    ticks at a time, had the demo's goal (`at_goal`) on top."""
    position = np.asarray(demo["position"], dtype=float)
    orientation = np.asarray(demo["orientation"], dtype=float)
    twist = np.asarray(demo["user_twist"], dtype=float)
    ticks, dt, goal = len(twist), float(demo["dt"]), demo["at_goal"]
    predictor.reset()
    right = 0
    for start in range(0, ticks, stride):
        block = twist[start : start + stride]
        moved = block.sum(axis=0) / len(block)
        posterior = predictor.update(
            position[start], orientation[start], moved[:3], moved[3:], dt * len(block)
        )
        right += len(block) * (int(np.argmax(posterior)) == goal)
    return right / max(1, ticks)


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
            if not (math.isfinite(value) and 0.0 <= value <= 1.0):
                raise ValueError(f"a score must be in [0, 1], got {name}={value}")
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
        return {"served": self.served, "scores": self.scores, "gain_over_served": gains}

    @classmethod
    def from_dict(cls, body: dict | None) -> Selection:
        if not body:
            return cls()
        scores = {c: [float(v) for v in body["scores"].get(c, [])] for c in CANDIDATES}
        if body["served"] not in CANDIDATES:
            raise ValueError(f"unknown served candidate {body['served']!r}")
        return cls(body["served"], scores)


def score_demo(demo: dict, scene: Scene, learned: np.ndarray) -> dict[str, float]:
    """A demo's score under each candidate, the learned weights as they were before it."""
    return {
        name: demo_accuracy(candidate_predictor(name, scene, learned), demo) for name in CANDIDATES
    }
