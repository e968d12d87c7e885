import numpy as np
import pytest

from learners.features import DEFAULT_WEIGHTS
from learners.prediction import GoalPredictor
from learners.selection import (
    CANDIDATES,
    MIN_PAIRS,
    START,
    WINDOW,
    Selection,
    demo_accuracy,
    served_weights,
)
from learners.transparency import replay
from tests.learners.test_transparency import GOALS, demo_through


def scores(learned: float, routes: float = 0.5, straight: float = 0.5) -> dict[str, float]:
    return {"learned": learned, "default_routes": routes, "default_straight": straight}


def test_a_new_user_is_served_the_default_and_one_good_demo_is_not_evidence_enough():
    selection = Selection()
    assert selection.served == START == "default_straight"
    for _ in range(MIN_PAIRS - 1):
        selection.add(scores(0.9))
    assert selection.served == START  # too few pairs for an interval
    selection.add(scores(0.85))
    assert selection.served == "learned"  # consistently better: the lower bound is above 0


def test_a_noisy_gain_does_not_switch_and_a_worse_candidate_never_does():
    selection = Selection()
    for learned in (0.9, 0.1, 0.95, 0.05, 0.9, 0.1):  # better on average, not reliably
        selection.add(scores(learned))
    assert selection.served == START
    worse = Selection()
    for _ in range(WINDOW + 3):
        worse.add(scores(0.3))
    assert worse.served == START and len(worse.scores["learned"]) == WINDOW


def test_the_choice_switches_back_when_the_evidence_turns():
    selection = Selection()
    for _ in range(4):
        selection.add(scores(0.9))
    assert selection.served == "learned"
    for _ in range(WINDOW):
        selection.add(scores(0.4, straight=0.8))  # the learned weights went wrong
    assert selection.served == "default_straight"


def test_the_evidence_is_kept_and_read_back_and_nonsense_is_refused():
    selection = Selection()
    for value in (0.7, 0.8, 0.9):
        selection.add(scores(value))
    body = selection.as_dict()
    again = Selection.from_dict(body)
    assert again.served == selection.served and again.scores == selection.scores
    assert set(body["gain_over_served"]) == set(CANDIDATES) - {selection.served}
    with pytest.raises(ValueError):
        selection.add(scores(float("nan")))
    with pytest.raises(ValueError):
        Selection.from_dict({"served": "oracle", "scores": {}})


def test_a_model_version_says_what_to_predict_with():
    learned = [0.5, 0.1, 0.0, 0.0, 0.0, 0.05, 0.3]
    weights, routes = served_weights({"weights": learned, "served": "learned"})
    assert routes and weights.tolist() == learned
    assert served_weights({"weights": learned})[1]  # versions before the choice: learned
    weights, routes = served_weights({"weights": learned, "served": "default_straight"})
    assert not routes and np.array_equal(weights, DEFAULT_WEIGHTS)
    assert served_weights({"weights": learned, "served": "default_routes"})[1]


def test_a_demos_accuracy_is_the_replays_and_its_stride_changes_it_little():
    target = GOALS.positions[0]
    demo = {**demo_through(np.array([0.3, 0.3, 0.1]), target), "at_goal": 0}
    predictor = GoalPredictor(GOALS)
    full = float(np.mean(replay(predictor, demo).argmax(axis=1) == 0))
    assert demo_accuracy(predictor, demo, stride=1) == pytest.approx(full)
    assert demo_accuracy(predictor, demo) == pytest.approx(full, abs=0.03)
