import numpy as np
import pytest

from learners.legibility.observer import Layout, cue_features
from learners.legibility.queries import snippet_for
from sim.observers import (
    BETA_RANGE,
    LAPSE_RANGE,
    THRESHOLD_RANGE,
    SimulatedObserver,
    draw_observers,
)

LAYOUT = Layout(
    np.array([0.3, 0.0, 0.38]),
    np.array([[0.58, -0.13, 0.08], [0.58, 0.0, 0.08], [0.58, 0.13, 0.08]]),
    np.array([0.03, 0.045, 0.06]),
)


def _snippet(goal: int, orientation=None, aperture=None, bend: float = 0.0):
    s = np.linspace(0.0, 1.0, 21)[:, None]
    positions = LAYOUT.start + s * (LAYOUT.goals[goal] - LAYOUT.start)
    positions[:, 1] += bend * np.sin(np.pi * s[:, 0])
    return snippet_for(LAYOUT, np.linspace(0, 3, 21), positions, orientation, aperture)


def test_observers_are_drawn_within_their_documented_ranges_and_repeat():
    observers = draw_observers(200, seed=4)
    assert [o.describe() for o in draw_observers(200, seed=4)] == [o.describe() for o in observers]
    weights = np.array([o.weights for o in observers])
    np.testing.assert_allclose(weights.sum(axis=1), 1.0)
    assert weights.mean(axis=0) == pytest.approx([1 / 3] * 3, abs=0.05)  # Dirichlet(1,1,1)
    for observer in observers:
        assert BETA_RANGE[0] <= observer.beta <= BETA_RANGE[1]
        assert THRESHOLD_RANGE[0] <= observer.threshold <= THRESHOLD_RANGE[1]
        assert LAPSE_RANGE[0] <= observer.lapse <= LAPSE_RANGE[1]
    with pytest.raises(ValueError, match="unknown observer kind"):
        draw_observers(1, 0, "psychic")


def test_answers_follow_the_answer_distribution():
    observer = SimulatedObserver(np.array([0.5, 0.3, 0.2]), 8.0, 0.5, 0.05)
    features = cue_features(LAYOUT, _snippet(1, 1, 1))[8]
    p = observer.answer_distribution(features)
    assert p.sum() == pytest.approx(1.0)
    rng = np.random.default_rng(0)
    answers = np.bincount([observer.answer(features, rng) for _ in range(20_000)], minlength=4)
    np.testing.assert_allclose(answers / 20_000, p, atol=0.015)


def test_an_observer_is_not_sure_while_nothing_is_shown():
    observer = SimulatedObserver(np.array([1 / 3] * 3), 20.0, 0.5, 0.0)
    p0 = observer.answer_distribution(cue_features(LAYOUT, _snippet(1))[0])
    assert p0[-1] == pytest.approx(1.0)  # three goals at a third each: below the threshold
    late = observer.answer_distribution(cue_features(LAYOUT, _snippet(1, 1, 1))[-5])
    assert np.argmax(late) == 1


def test_misspecified_observers_read_differently():
    weights = np.array([0.2, 0.4, 0.4])
    model = SimulatedObserver(weights, 10.0, 0.5, 0.0, "model")
    late = SimulatedObserver(weights, 10.0, 0.5, 0.0, "late")
    l1 = SimulatedObserver(weights, 10.0, 0.5, 0.0, "l1")
    shown = _snippet(0, 2, 2)
    early = 4  # a fifth of the reach
    np.testing.assert_array_equal(late.features(LAYOUT, shown)[early, :, 1:], 0.0)
    assert np.any(model.features(LAYOUT, shown)[early, :, 1:] != 0.0)
    np.testing.assert_allclose(late.features(LAYOUT, shown)[-3], model.features(LAYOUT, shown)[-3])
    bent = _snippet(0, bend=0.05)
    assert not np.allclose(l1.features(LAYOUT, bent)[..., 0], model.features(LAYOUT, bent)[..., 0])


def test_an_in_family_observer_answers_through_the_outside_observers_interface():
    from learners.legibility.observer import Snippet

    layout = Layout(np.zeros(3), np.array([[0.4, -0.1, 0.0], [0.4, 0.1, 0.0]]), np.full(2, 0.04))
    k = 5
    positions = np.column_stack([np.linspace(0, 0.3, k), np.linspace(0, 0.07, k), np.zeros(k)])
    snippet = Snippet(
        np.linspace(0, 2, k), positions, np.tile([0, 0, -1.0], (k, 1)), np.full(k, 0.08)
    )
    observer = draw_observers(1, seed=0)[0]
    rows = observer.distributions(layout, snippet)
    features = observer.features(layout, snippet)
    assert rows.shape == (k, 3)
    for row, f in zip(rows, features, strict=True):
        np.testing.assert_allclose(row, observer.answer_distribution(f))
    rng_a, rng_b = np.random.default_rng(4), np.random.default_rng(4)
    assert observer.answer_at(layout, snippet, 3, rng_a) == observer.answer(features[3], rng_b)
