import math

import numpy as np
import pytest

from learners.evaluation import (
    accuracy_by_seen,
    brier,
    calibration_error,
    mean_log_p,
    paired_bootstrap,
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
