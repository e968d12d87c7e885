"""The learning rule: how much a demo may teach, the learner, the weights a model stores,
and the predictor a learned user gets."""

import numpy as np
import pytest

from learners.costs.goal_learning import (
    add_demo,
    demo_weight,
    learned_weights,
    new_learner,
    predictor_for,
)
from learners.intent.features import DEFAULT_WEIGHTS, StraightLineCost
from learners.intent.routes import RouteCost
from sim.scenes import make_scene


def test_the_rejection_rule():
    goal = 0
    right = np.tile([0.9, 0.1], (100, 1))
    wrong = np.tile([0.1, 0.9], (100, 1))
    demo = {"outcome": "closed", "at_goal": goal, "posterior": right, "alpha": np.full(100, 0.8)}
    assert demo_weight(**demo) == (1.0, "")
    bent = {**demo, "posterior": np.vstack([wrong[:40], right[:60]])}
    weight, reason = demo_weight(**bent)
    assert weight == 0.0 and "40%" in reason
    half = {**demo, "posterior": np.vstack([wrong[:15], right[:85]])}
    assert demo_weight(**half)[0] == 0.5
    timid = {**bent, "alpha": np.zeros(100)}  # wrong, but the robot did not lead: kept
    assert demo_weight(**timid)[0] == 1.0
    assert demo_weight(**{**demo, "outcome": "ended", "at_goal": None})[0] == 0.0


def test_a_learned_user_is_predicted_along_routes_past_the_wall():
    scene = make_scene(4, "wall")
    default = predictor_for(scene, DEFAULT_WEIGHTS, learned=False)
    learned = predictor_for(scene, np.array([1.0, 0, 0, 2.0, 0, 0.05, 0]), learned=True)
    assert isinstance(default.cost, StraightLineCost)
    assert isinstance(learned.cost, RouteCost) and learned.cost.obstacles == scene.obstacles


def test_the_learner_starts_at_the_default_weights_and_stores_them_path_scaled():
    learner = new_learner()
    np.testing.assert_allclose(learned_weights(learner), DEFAULT_WEIGHTS)
    scene = make_scene(4, "wall")
    goal = 0
    grasp = scene.objects[goal].grasps[0]
    start = scene.start_position
    over = np.array([start[0], start[1], 0.45])
    path = np.vstack(
        [np.linspace(start, over, 20), np.linspace(over, grasp.pregrasp, 40), grasp.position]
    )
    orientations = np.tile(grasp.orientation, (len(path), 1))
    add_demo(learner, scene.goal_set().goals[goal], scene.obstacles, path, orientations, 1.0)
    learner.fit()
    weights = learned_weights(learner)
    kept = learner.demo_features[:1]
    assert float((kept @ weights)[0]) == pytest.approx(float(kept[0, 0]), rel=1e-6)
