import math

import numpy as np
import pytest

from bench.tick import synthetic_goals
from learners.intent.scripted import DEFAULT_BIAS, WrongPrediction, script_of

GOALS = synthetic_goals(np.random.default_rng(3), objects=5, grasps=2)


def test_the_wrong_goals_odds_are_raised_by_e_to_the_bias_until_the_share_of_the_way():
    script = WrongPrediction(GOALS, target=1, wrong=3, until=0.5, bias=2.0)
    pregrasp = GOALS.goals[1].grasps[0].pregrasp
    start = pregrasp + np.array([0.0, 0.0, 0.4])
    posterior = np.array([0.1, 0.5, 0.2, 0.1, 0.1])
    acted = script.apply(posterior, start)
    odds = acted[3] / (1 - acted[3])
    assert odds == pytest.approx(math.exp(2.0) * 0.1 / 0.9)
    others = np.delete(acted, 3) / np.delete(posterior, 3)
    assert np.allclose(others, others[0])  # the rest keep their ratios
    assert script.apply(posterior, pregrasp + np.array([0.0, 0.0, 0.21])) is not posterior
    # half the way covered: released, and the predictor's own belief is the robot's
    assert script.apply(posterior, pregrasp + np.array([0.0, 0.0, 0.2])) is posterior
    # for good, even where the hand goes back
    assert script.apply(posterior, start) is posterior


def test_a_new_episode_measures_the_way_again_and_is_wrong_again():
    script = WrongPrediction(GOALS, target=0, wrong=2, until=0.5)
    pregrasp = GOALS.goals[0].grasps[0].pregrasp
    posterior = np.full(5, 0.2)
    script.apply(posterior, pregrasp + 0.3)
    assert script.apply(posterior, pregrasp) is posterior
    script.reset()
    assert script.apply(posterior, pregrasp + 0.1)[2] > 0.9  # the new start: progress 0
    assert script.progress(pregrasp + 0.05) == pytest.approx(0.5)


def test_the_target_is_measured_to_its_nearest_pregrasp():
    script = WrongPrediction(GOALS, target=4, wrong=0)
    grasps = GOALS.goals[4].grasps
    near = grasps[1].pregrasp + np.array([0.1, 0.0, 0.0])
    script.apply(np.full(5, 0.2), near)
    expected = grasps[int(np.argmin([np.linalg.norm(g.pregrasp - near) for g in grasps]))]
    assert np.allclose(script._pregrasp, expected.pregrasp)


@pytest.mark.parametrize(
    "target, wrong, until, bias, says",
    [
        (0, 0, 0.5, 4.0, "must differ"),
        (5, 0, 0.5, 4.0, "target goal 5"),
        (0, -1, 0.5, 4.0, "wrong goal -1"),
        (0, 1, 0.0, 4.0, "until"),
        (0, 1, 1.5, 4.0, "until"),
        (0, 1, 0.5, 0.0, "bias"),
        (0, 1, 0.5, math.nan, "bias"),
    ],
)
def test_a_script_that_cannot_run_is_refused_saying_why(target, wrong, until, bias, says):
    with pytest.raises(ValueError, match=says):
        WrongPrediction(GOALS, target, wrong, until, bias)


def test_a_trial_gives_its_script():
    assert script_of(None, GOALS) is None
    assert script_of({"target": 2}, GOALS) is None
    assert script_of({"target": 2, "wrong": None}, GOALS) is None
    with pytest.raises(ValueError, match="target 9"):
        script_of({"target": 9}, GOALS)
    script = script_of({"target": 2, "wrong": {"goal": 4}}, GOALS)
    assert (script.target, script.wrong, script.bias) == (2, 4, DEFAULT_BIAS)
