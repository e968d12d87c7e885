import numpy as np
import pytest

from learners.costs.selection import (
    CANDIDATES,
    MIN_PAIRS,
    START,
    STRIDE,
    WINDOW,
    Selection,
    score_demo,
    served_weights,
)
from learners.intent.features import DEFAULT_WEIGHTS
from learners.intent.prediction import GoalPredictor
from sim.scenes import make_scene
from tests.learners.intent.test_replay import DT, wandering_demo


def scores(learned: float, routes: float = -0.7, straight: float = -0.7) -> dict[str, float]:
    """A demo's mean log P(goal) under each candidate."""
    return {"learned": learned, "default_routes": routes, "default_straight": straight}


def test_a_new_user_is_served_the_default_and_one_good_demo_is_not_evidence_enough():
    selection = Selection()
    assert selection.served == START == "default_straight"
    for _ in range(MIN_PAIRS - 1):
        selection.add(scores(-0.1))
    assert selection.served == START  # too few pairs for an interval
    selection.add(scores(-0.15))
    assert selection.served == "learned"  # consistently better: the lower bound is above 0


def test_a_noisy_gain_does_not_switch_and_a_worse_candidate_never_does():
    selection = Selection()
    for learned in (-0.1, -1.3, -0.05, -1.35, -0.1, -1.3):  # better on average, not reliably
        selection.add(scores(learned))
    assert selection.served == START
    worse = Selection()
    for _ in range(WINDOW + 3):
        worse.add(scores(-1.0))
    assert worse.served == START and len(worse.scores["learned"]) == WINDOW


def test_the_choice_switches_back_when_the_evidence_turns():
    selection = Selection()
    for _ in range(4):
        selection.add(scores(-0.1))
    assert selection.served == "learned"
    for _ in range(WINDOW):
        selection.add(scores(-0.9, straight=-0.2))  # the learned weights went wrong
    assert selection.served == "default_straight"


def test_the_evidence_is_kept_and_read_back_and_nonsense_is_refused():
    selection = Selection()
    for value in (-0.3, -0.2, -0.1):
        selection.add(scores(value))
    body = selection.as_dict()
    again = Selection.from_dict(body)
    assert again.served == selection.served and again.scores == selection.scores
    assert set(body["gain_over_served"]) == set(CANDIDATES) - {selection.served}
    for bad in (float("nan"), 0.5):  # not a log-probability
        with pytest.raises(ValueError):
            selection.add(scores(bad))
    with pytest.raises(ValueError):
        Selection.from_dict({"served": "oracle", "scores": {}})
    # kept before the score was the log-likelihood: the choice stays, the accuracies go
    old = Selection.from_dict({"served": "learned", "scores": {"learned": [0.9, 0.8]}})
    assert old.served == "learned" and old.scores == {c: [] for c in CANDIDATES}


def test_a_model_version_says_what_to_predict_with():
    learned = [0.5, 0.1, 0.0, 0.0, 0.0, 0.05, 0.3]
    weights, routes = served_weights({"weights": learned, "served": "learned"})
    assert routes and weights.tolist() == learned
    assert served_weights({"weights": learned})[1]  # versions before the choice: learned
    weights, routes = served_weights({"weights": learned, "served": "default_straight"})
    assert not routes and np.array_equal(weights, DEFAULT_WEIGHTS)
    assert served_weights({"weights": learned, "served": "default_routes"})[1]


def test_a_demos_scores_are_each_candidates_mean_log_p_fed_the_replays_blocks():
    scene = make_scene(11, "wall")
    demo = {**wandering_demo(scene, np.random.default_rng(1), ticks=90), "at_goal": 0}
    learned = np.array([0.3, 0.6, 0.1, 0.4, 0.8, 0.2, 0.5])
    got = score_demo(demo, scene, learned)
    for name, weights, obstacles in (
        ("learned", learned, scene.obstacles),
        ("default_routes", DEFAULT_WEIGHTS, scene.obstacles),
        ("default_straight", DEFAULT_WEIGHTS, None),
    ):
        predictor = GoalPredictor(scene.goal_set(), weights, obstacles=obstacles)
        logs, ticks = [], []
        for start in range(0, 90, STRIDE):
            block = demo["user_twist"][start : start + STRIDE]
            moved = block.mean(axis=0)
            p = predictor.update(
                demo["position"][start],
                demo["orientation"][start],
                moved[:3],
                moved[3:],
                DT * len(block),
            )
            logs.append(np.log(p[0]))
            ticks.append(len(block))
        assert got[name] == pytest.approx(np.average(logs, weights=ticks), abs=1e-9)
