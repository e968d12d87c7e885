"""Learning a user's cost weights from their demos while the robot assists them: how much a
demo may teach (the rejection rule), the user's learner, adding a demo to it, and the
weights a model stores. The goal-learner service (services/goal_learner.py) runs this on
each demo from the wire; `assist bench learning` runs it on simulated users' demos.

The rejection rule (learning while assisting): a demo whose prediction was wrong while the
robot was leading (alpha >= LED_ALPHA) for more than DROP_ABOVE of its ticks was bent by the
robot and is dropped (weight 0); between HALVE_ABOVE and DROP_ABOVE it counts half. A demo
that reached no goal teaches nothing (weight 0).
"""

from __future__ import annotations

import numpy as np

from learners.candidates import constraint_terms
from learners.features import DEFAULT_WEIGHTS, N_FEATURES
from learners.goals import Goal
from learners.maxmargin import MaxMarginLearner
from learners.prediction import GoalPredictor
from learners.scene import Box, Scene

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
    clear routes (learners/candidates.py) to that goal's grasps, counting `weight`."""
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
    route under them, past the scene's obstacles, as the learner assumed (learners/routes.py)."""
    obstacles = scene.obstacles if learned else None
    return GoalPredictor(scene.goal_set(), weights, obstacles=obstacles)
