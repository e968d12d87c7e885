"""Learning a user's cost weights from their demos while the robot assists them: how much a
demo may teach (the rejection rule), the user's learner, adding a demo to it, the weights a
model stores, and `OnlineLearning`, the one online step (weigh, score, add, fit, select).
The goal-learner service (services/goal_learner.py) runs that step on each demo from the
wire, and every bench that learns (learning, eval, arbitration) runs the same step on
simulated users' demos, so a bench measures what the service does.

The rejection rule (learning while assisting): a demo whose prediction was wrong while the
robot was leading (alpha >= LED_ALPHA) for more than DROP_ABOVE of its ticks was bent by the
robot and is dropped (weight 0); between HALVE_ABOVE and DROP_ABOVE it counts half. A demo
that reached no goal teaches nothing (weight 0).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from learners.base.goals import Goal
from learners.base.scene import Box, Scene
from learners.costs.candidates import constraint_terms
from learners.costs.maxmargin import MaxMarginLearner
from learners.costs.selection import Selection, score_demo, served_weights
from learners.intent.features import DEFAULT_WEIGHTS, FEATURE_NAMES, N_FEATURES
from learners.intent.prediction import GoalPredictor

LED_ALPHA = 0.2
DROP_ABOVE = 0.25
HALVE_ABOVE = 0.10
LOSS_SCALE = 5.0  # loss in metres x this: 2 cm apart costs about a 10 cm longer path


def demo_weight(
    outcome: str, at_goal: int | None, posterior: np.ndarray, alpha: np.ndarray
) -> tuple[float, str]:
    """How much a demo may teach, and why (the rejection rule in the module docstring)."""
    if outcome != "closed" or at_goal is None:
        return 0.0, "reached no goal"
    posterior = np.asarray(posterior, dtype=float)
    alpha = np.asarray(alpha, dtype=float)
    bent = float(np.mean((posterior.argmax(axis=1) != at_goal) & (alpha >= LED_ALPHA)))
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
    goal: Goal,
    obstacles: tuple[Box, ...],
    positions: np.ndarray,
    orientations: np.ndarray,
    weight: float,
) -> None:
    """Give a demo to `goal` past `obstacles` to the learner: its constraints against the
    clear routes (learners/costs/candidates.py) to that goal's grasps, counting `weight`."""
    features, candidates, losses = constraint_terms(
        positions, orientations, goal, loss_scale=LOSS_SCALE, obstacles=obstacles
    )
    learner.add_demo(features, candidates, losses, weight)


def learned_weights(learner: MaxMarginLearner) -> np.ndarray:
    """What a model stores: the learner's weights in metres of path (path_scaled), or the
    default ones before any demo taught something."""
    if not np.any(learner.demo_weights > 0) or not np.any(learner.weights > 0):
        return DEFAULT_WEIGHTS.copy()
    return learner.path_scaled()


def predictor_for(scene: Scene, weights: np.ndarray, learned: bool) -> GoalPredictor:
    """The predictor for a user: the default weights predict along straight lines (cheap,
    and right for path length in open scenes); learned weights along the cheapest clear
    route under them, past the scene's obstacles, as the learner assumed
    (learners/intent/routes.py)."""
    obstacles = scene.obstacles if learned else None
    return GoalPredictor(scene.goal_set(), weights, obstacles=obstacles)


@dataclass(frozen=True)
class Step:
    """What one demo did to a user's model."""

    weight: float  # what the rejection rule let it teach (0: not learned from)
    reason: str  # why it was down-weighted or dropped ("" when kept whole)
    scores: dict[str, float] | None  # its prequential score per candidate (None: not scored)
    weights: np.ndarray  # the learned weights after it
    served: str  # the candidate served after it (learners/costs/selection.py)


class OnlineLearning:
    """One user's online learning, written once: weigh a demo by the rejection rule; if it
    may teach, score it under every candidate as they stand (prequential, before it is
    learned from), let the selection switch on that evidence, add its constraints and re-fit.

    `reject` False takes every demo that reached a goal whole (the bench's control for the
    rule)."""

    def __init__(self, selection: Selection | None = None, reject: bool = True):
        self.learner = new_learner()
        self.selection = selection if selection is not None else Selection()
        self.reject = reject

    def weigh(self, demo: dict) -> tuple[float, str]:
        """How much `demo` may teach, and why (the rejection rule, unless turned off)."""
        if not self.reject and demo["at_goal"] is not None:
            return 1.0, ""
        return demo_weight(demo["outcome"], demo["at_goal"], demo["posterior"], demo["alpha"])

    def step(self, demo: dict, scene: Scene) -> Step:
        """Learn from one new demo in `scene` (its position, orientation, user_twist, dt,
        posterior, alpha, outcome and at_goal)."""
        weight, reason = self.weigh(demo)
        scores = None
        if weight > 0:
            scores = score_demo(demo, scene, learned_weights(self.learner))
            self.selection.add(scores)
            self.absorb(demo, scene, weight)
            self.learner.fit()
        return Step(weight, reason, scores, learned_weights(self.learner), self.selection.served)

    def absorb(self, demo: dict, scene: Scene, weight: float) -> None:
        """Add a demo's constraints without scoring or re-fitting: rebuilding a user's learner
        from the demos a store kept (with the weights it gave them), then one `fit`."""
        goal = scene.goal_set().goals[demo["at_goal"]]
        add_demo(self.learner, goal, scene.obstacles, demo["position"], demo["orientation"], weight)

    def fit(self) -> None:
        if self.learner.demos_seen:
            self.learner.fit()

    def params(self) -> dict:
        """A model version's params: the learned weights and the candidate served."""
        return {
            "weights": learned_weights(self.learner).tolist(),
            "features": list(FEATURE_NAMES),
            "served": self.selection.served,
        }

    def metrics(self) -> dict:
        """A model version's metrics: how many demos, the QP's objective (None before any
        fit), the selection."""
        return {
            "demos": self.learner.demos_seen,
            "objective": self.learner.objective if self.learner.demos_seen else None,
            "selection": self.selection.as_dict(),
        }

    def served_predictor(self, scene: Scene) -> GoalPredictor:
        """The predictor this user is served now, in `scene` (what a new session would get)."""
        weights, routes = served_weights(self.params())
        return predictor_for(scene, weights, routes)
