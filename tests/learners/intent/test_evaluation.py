import math

import numpy as np
import pytest

from learners.intent.evaluation import (
    MIN_EPISODES,
    accuracy_by_seen,
    belief_bins,
    brier,
    calibration_error,
    episode_scores,
    error_of_bins,
    guess_scores,
    mean_log_p,
    paired_bootstrap,
    recommend,
    settled_at,
)

# 4 ticks over 2 goals, the true goal 0: wrong, wrong, right, right
BELIEF = np.array([[0.2, 0.8], [0.4, 0.6], [0.7, 0.3], [0.9, 0.1]])


def test_every_figure_of_one_episode_by_hand():
    assert mean_log_p(BELIEF, 0) == pytest.approx(np.mean(np.log([0.2, 0.4, 0.7, 0.9])))
    assert settled_at(BELIEF, 0) == pytest.approx(0.5)
    # per tick: 2 (p0 - 1)^2 with two goals -> 2 * (0.64, 0.36, 0.09, 0.01)
    assert brier(BELIEF, 0) == pytest.approx(2 * (0.64 + 0.36 + 0.09 + 0.01) / 4)
    # 4 ticks in 2 bins of the motion seen: the first half wrong, the second right
    assert accuracy_by_seen(BELIEF, 0, bins=2) == [0.0, 1.0]
    four = accuracy_by_seen(BELIEF, 0, bins=4)
    assert four == [0.0, 0.0, 1.0, 1.0]
    assert all(math.isnan(v) for v in accuracy_by_seen(BELIEF[:1], 0, bins=3)[:2])
    assert mean_log_p(np.array([[0.0, 1.0]]), 0) == pytest.approx(math.log(1e-12))
    with pytest.raises(ValueError):
        brier(BELIEF, 2)


def test_calibration_error_is_zero_when_confidence_matches_accuracy():
    # top confidence 0.75 on each of 4 ticks, right on 3 of them: calibrated
    calibrated = np.array([[0.75, 0.25]] * 3 + [[0.25, 0.75]])
    assert calibration_error([calibrated], [0]) == pytest.approx(0.0)
    # sure (0.95) and right half the time: |0.5 - 0.95|
    overconfident = np.array([[0.95, 0.05], [0.05, 0.95]])
    assert calibration_error([overconfident], [0]) == pytest.approx(0.45)


def test_the_paired_bootstrap_brackets_the_mean_and_is_repeatable():
    rng = np.random.default_rng(3)
    gains = rng.normal(0.5, 1.0, 400)  # a known mean gain: 0.5, standard error 0.05
    mean, low, high = paired_bootstrap(gains, seed=1)
    assert low < 0.5 < high and low > 0.3 and high < 0.7
    assert (mean, low, high) == paired_bootstrap(gains, seed=1)
    nothing = paired_bootstrap(rng.normal(0.0, 1.0, 400), seed=1)
    assert nothing[1] < 0.0 < nothing[2]
    with pytest.raises(ValueError):
        paired_bootstrap(np.array([]))


def test_calibration_bins_of_many_episodes_pool_like_their_ticks():
    a = np.array([[0.95, 0.05], [0.05, 0.95]])
    b = np.array([[0.75, 0.25]] * 3 + [[0.25, 0.75]])
    pooled = belief_bins(a, 0) + belief_bins(b, 0)
    assert error_of_bins(pooled) == pytest.approx(calibration_error([a, b], [0, 0]))
    # 6 ticks: 0.95 bin (2 ticks, 1 right: gap 0.45), 0.75 bin (4 ticks, 3 right: gap 0)
    assert error_of_bins(pooled) == pytest.approx(2 / 6 * 0.45)
    assert math.isnan(error_of_bins(np.zeros((10, 3))))


def test_an_episode_row_and_a_guess_by_hand():
    row = episode_scores(BELIEF, 0)
    assert row["accuracy"] == 0.5 and row["settled_at"] == pytest.approx(0.5)
    assert row["mean_log_p"] == pytest.approx(mean_log_p(BELIEF, 0))
    assert len(row["accuracy_by_seen"]) == 10
    guess = guess_scores(np.array([0.5, 0.3, 0.2]), 1)
    assert guess == {"log_loss": pytest.approx(-math.log(0.3)), "right": False, "confidence": 0.5}
    with pytest.raises(ValueError):
        guess_scores(np.array([0.5, 0.5]), 2)


def test_the_recommendation_keeps_what_earned_it_and_never_the_unproven():
    n = MIN_EPISODES
    assert recommend({}, None) == (None, recommend({}, None)[1])
    gains = {1: (20, 0.3, 0.1), 2: (15, 0.4, 0.2), 3: (3, 0.9, 0.5)}  # 3: too few to judge
    assert recommend(gains, 4)[0] == 4  # too new to judge, and it learned from v2 on
    assert recommend(gains, 3)[0] == 3
    assert recommend(gains, 2)[0] == 2  # current, and it earned it
    assert recommend(gains, 1)[0] == 1
    failing = {1: (20, 0.3, 0.1), 2: (n, -0.2, -0.4)}
    version, why = recommend(failing, 2)
    assert version == 1 and "v2 does not" in why  # the current one was judged and failed
    assert recommend({1: (20, 0.3, -0.1)}, 1)[0] is None
    assert recommend({1: (20, 0.3, -0.1)}, None)[0] is None
    assert recommend({1: (n, 0.3, 0.01)}, None)[0] == 1


def test_a_tie_at_the_top_earns_chance_and_is_never_settled():
    uniform = np.full((6, 3), 1 / 3)
    row = episode_scores(uniform, 0)
    assert row["accuracy"] == pytest.approx(1 / 3) and row["settled_at"] == 1.0
    assert accuracy_by_seen(uniform, 2, bins=2) == pytest.approx([1 / 3, 1 / 3])
