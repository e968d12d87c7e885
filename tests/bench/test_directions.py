"""The directions docs/science.md claims for learning a user's costs, each on a small seeded
run of the benches' own simulated users and the goal-learner's own step: they could come out
the other way, and did in earlier versions of the code."""

from __future__ import annotations

import numpy as np
import pytest

from bench.arbitration import Task, run_session
from bench.learning import LearningConfig, UserJob, record_episode
from learners.costs.goal_learning import OnlineLearning, demo_weight, learned_weights
from learners.costs.selection import score_demo
from learners.intent.features import DEFAULT_WEIGHTS
from sim.users import sample_true_weights, sample_user

CONFIG = LearningConfig(seed=11)


def _user(strategy: str, index: int = 0):
    rng = np.random.default_rng([CONFIG.seed, index])
    return (
        UserJob(strategy, index, False, CONFIG),
        sample_user(strategy, rng),
        (sample_true_weights(strategy, rng)),
    )


@pytest.mark.slow
def test_a_user_going_over_the_wall_is_predicted_better_with_learned_weights():
    """Over users' hidden weights are far from path length: six demos of their own make
    the learned weights predict held-out episodes better (mean log P of the goal) than the
    default weights along the same routes (docs/science.md: over +0.136 per tick)."""
    job, params, weights = _user("over")
    learning = OnlineLearning()
    for k in range(6):
        learning.step(*reversed(record_episode(job, 2, k, params, weights)))
    learned = learned_weights(learning.learner)
    assert not np.allclose(learned, DEFAULT_WEIGHTS)
    gains = []
    for k in range(3):
        scene, demo = record_episode(job, 1, k, params, weights)
        scores = score_demo(demo, scene, learned)
        gains.append(scores["learned"] - scores["default_routes"])
    assert np.mean(gains) > 0.0, gains


@pytest.mark.slow
def test_the_rejection_rule_drops_bent_demos_and_keeps_assisted_clean_ones():
    """Under aggressive assistance sure of a wrong goal the path is bent and the demo is
    dropped; sure of the user's own goal, the robot leads too but the demo is kept: the
    rule tells the two apart by the prediction, not by the robot leading. (In easy scenes:
    in wall scenes the straight-line P pushes many assisted users into the wall.)"""
    job, params, weights = _user("direct", 1)
    job = UserJob("direct", 1, False, LearningConfig(seed=CONFIG.seed, scenes="easy"))
    dropped = {"wrong": [], "right": []}
    for k in range(4):
        for assisted in dropped:
            _, demo = record_episode(job, 2, k, params, weights, assisted)
            if demo["at_goal"] is None:
                continue
            assert np.mean(demo["alpha"]) > 0.0  # the robot led in both
            weight, _ = demo_weight(
                demo["outcome"], demo["at_goal"], demo["posterior"], demo["alpha"]
            )
            dropped[assisted].append(weight == 0.0)
    assert dropped["wrong"] and dropped["right"]
    assert np.mean(dropped["wrong"]) > np.mean(dropped["right"]), dropped


@pytest.mark.slow
def test_aggressive_assistance_is_faster_than_timid_where_the_robot_starts_right():
    """docs/science.md: with these simulated users more assistance is faster, in every cell
    where the robot's prediction starts right; the same user, tasks and seeds in both."""
    strategy_rng = np.random.default_rng([CONFIG.seed, 0])
    params = sample_user("direct", strategy_rng)
    weights = sample_true_weights("direct", strategy_rng)
    tasks = [Task("easy", seed, 0.5, False, 0.0, seed + 1) for seed in (101, 202, 303)]
    total = {
        mode: sum(e["time_s"] for e in run_session(params, weights, tasks, mode)["episodes"])
        for mode in ("timid", "aggressive")
    }
    assert total["aggressive"] < total["timid"], total
