import math

import numpy as np
import pytest

from learners.legibility.cue_bank import bank_features
from learners.legibility.observer import (
    DOWN,
    LAPSE,
    OPEN,
    SHARPNESS,
    Layout,
    Snippet,
    Theta,
    answer_probabilities,
    answer_table,
    cue_features,
    legibility,
    time_to_correct,
)
from learners.legibility.observer_belief import ObserverBelief, answer_observations
from learners.legibility.queries import (
    PRESS_STOP,
    QuerySession,
    build_pool,
    checkpoints,
    choose_query,
    mutual_information,
    press_features,
    snippet_for,
)

LAYOUT = Layout(
    np.array([0.3, 0.0, 0.38]),
    np.array([[0.58, -0.13, 0.08], [0.58, 0.0, 0.08], [0.58, 0.13, 0.08]]),
    np.array([0.03, 0.045, 0.06]),
)


def _line(goal: int, samples: int = 21) -> tuple[np.ndarray, np.ndarray]:
    s = np.linspace(0.0, 1.0, samples)[:, None]
    return np.linspace(0.0, 3.0, samples), LAYOUT.start + s * (LAYOUT.goals[goal] - LAYOUT.start)


def test_cues_say_nothing_until_the_motion_shows_them():
    times, positions = _line(1)
    neutral = snippet_for(LAYOUT, times, positions, None, None)
    phi = cue_features(LAYOUT, neutral)
    np.testing.assert_allclose(phi[0], 0.0, atol=1e-12)  # nothing seen yet
    np.testing.assert_allclose(phi[:, 1, 0], 0.0, atol=1e-12)  # straight at goal 1
    assert np.all(phi[1:, [0, 2], 0] < 0)  # and away from the others
    np.testing.assert_allclose(phi[..., 1:], 0.0, atol=1e-12)  # a neutral hand says nothing
    shown = cue_features(LAYOUT, snippet_for(LAYOUT, times, positions, 2, 0))
    mid = len(times) // 2
    assert np.argmax(shown[mid, :, 1]) == 2  # turned toward goal 2
    assert np.argmax(shown[mid, :, 2]) == 0  # preshaped to goal 0


def _brute_force(features: np.ndarray, weights, beta: float, tau: float) -> list[float]:
    logits = [beta * sum(w * f for w, f in zip(weights, row, strict=True)) for row in features]
    z = sum(math.exp(v) for v in logits)
    belief = [math.exp(v) / z for v in logits]
    unsure = [1.0 / (1.0 + math.exp(-SHARPNESS * (tau - b))) for b in belief]
    p = [b * (1 - u) for b, u in zip(belief, unsure, strict=True)]
    p.append(sum(b * u for b, u in zip(belief, unsure, strict=True)))
    return [(1 - LAPSE) * v + LAPSE / len(p) for v in p]


def test_answer_probabilities_match_a_brute_force_computation():
    rng = np.random.default_rng(0)
    features = rng.normal(size=(3, 3))
    weights = rng.dirichlet(np.ones(3), size=4)
    beta = np.array([1.0, 5.0, 20.0, 50.0])
    tau = np.array([0.2, 0.5, 0.7, 0.9])
    p = answer_probabilities(features, Theta(weights, beta, tau))
    for m in range(4):
        np.testing.assert_allclose(p[m], _brute_force(features, weights[m], beta[m], tau[m]))
    assert np.allclose(p.sum(axis=1), 1.0)


def test_the_answers_first_table_is_the_answer_probabilities_in_float32():
    rng = np.random.default_rng(1)
    stops = rng.normal(size=(6, 4, 3))  # 6 stops, 4 goals
    theta = Theta(rng.dirichlet(np.ones(3), size=5), rng.uniform(1, 50, 5), rng.uniform(0, 1, 5))
    table = answer_table(stops, theta)
    assert table.dtype == np.float32 and table.shape == (5, 6, 5)  # answers, stops, particles
    np.testing.assert_allclose(
        table.transpose(2, 1, 0), answer_probabilities(stops, theta), atol=2e-6
    )


def test_legibility_weights_early_moments_most_and_time_to_correct():
    times = np.linspace(0.0, 1.0, 101)
    assert legibility(times, np.full(101, 0.4)) == pytest.approx(0.4)
    early = legibility(times, (times < 0.5).astype(float))
    late = legibility(times, (times >= 0.5).astype(float))
    assert early == pytest.approx(0.75, abs=0.01) and late == pytest.approx(0.25, abs=0.01)
    p = np.zeros((101, 3))
    p[:, 2] = 1.0
    p[60:, 2], p[60:, 1] = 0.0, 1.0  # goal 1 from 0.6 on
    p[70, 1], p[70, 0] = 0.0, 1.0  # but not at 0.7
    assert time_to_correct(times, p, 1) == pytest.approx(0.71)
    assert time_to_correct(times, p, 2) == pytest.approx(1.0)


def test_particle_updates_match_an_exact_grid_posterior():
    """A 2-parameter observer (the path's share of the weight against orientation's, and
    beta), particles from the prior, answers weak enough that no resampling happens."""
    rng = np.random.default_rng(1)
    count = 20_000
    share = rng.uniform(0.0, 1.0, count)
    beta = np.exp(rng.uniform(0.0, np.log(10.0), count))
    particles = Theta(
        np.column_stack([share, 1 - share, np.zeros(count)]), beta, np.full(count, 0.1)
    )
    belief = ObserverBelief(particles, seed=0)
    grid_share, grid_log_beta = np.meshgrid(
        np.linspace(0, 1, 201), np.linspace(0, np.log(10.0), 201), indexing="ij"
    )
    grid = Theta(
        np.column_stack([grid_share.ravel(), 1 - grid_share.ravel(), np.zeros(grid_share.size)]),
        np.exp(grid_log_beta.ravel()),
        np.full(grid_share.size, 0.1),
    )
    log_posterior = np.zeros(grid_share.size)
    for _ in range(4):
        features = rng.normal(scale=0.15, size=(3, 3))
        answer = int(rng.integers(3))  # a goal
        belief.update([(features, answer)])
        log_posterior += np.log(answer_probabilities(features, grid)[:, answer])
    assert belief.resamples == 0
    posterior = np.exp(log_posterior - log_posterior.max())
    posterior /= posterior.sum()
    exact_share = posterior @ grid_share.ravel()
    exact_log_beta = posterior @ grid_log_beta.ravel()
    assert belief.weights @ share == pytest.approx(exact_share, abs=0.01)
    assert belief.weights @ np.log(beta) == pytest.approx(exact_log_beta, abs=0.02)


def test_the_belief_is_deterministic_for_a_seed_and_resamples_when_it_must():
    features = 5.0 * np.array([[0.0, 2.0, 0.0], [-2.0, 0.0, 0.0], [-2.0, -1.0, 0.0]])
    beliefs = [ObserverBelief.from_prior(seed=3, count=500) for _ in range(2)]
    for belief in beliefs:
        for answer in (3, 1, 3, 0, 3, 1):  # unlikely answers: the weight concentrates
            belief.update([(features, answer)])
    assert beliefs[0].resamples > 0
    np.testing.assert_array_equal(beliefs[0].particles.weights, beliefs[1].particles.weights)
    with pytest.raises(ValueError, match="not one of"):
        beliefs[0].update([(features, 7)])


def test_mutual_information_matches_an_enumeration():
    rng = np.random.default_rng(2)
    particles = Theta(
        rng.dirichlet(np.ones(3), size=6), rng.uniform(2, 30, 6), rng.uniform(0.3, 0.8, 6)
    )
    belief = ObserverBelief(particles, log_weights=np.log(rng.dirichlet(np.ones(6))))
    features = rng.normal(size=(8, 3, 3))
    gain = mutual_information(belief, features)
    w = belief.weights
    for n in range(8):
        p = answer_probabilities(features[n], particles)  # (6, 4)
        mean = w @ p
        expected = sum(
            w[m] * p[m, a] * math.log(p[m, a] / mean[a]) for m in range(6) for a in range(4)
        )
        assert gain[n] == pytest.approx(expected, abs=1e-5)


def _pool():
    paths = {(g, "predictable"): _line(g) for g in range(3)}
    return build_pool(LAYOUT, paths)


def test_the_pool_holds_cue_conflicts_and_the_choice_takes_the_most_informative():
    pool = _pool()
    assert len(pool) == 3 * 9 * 4
    assert any(q.cue_conflict for q in pool)
    assert all(q.distractor == 1 for q in pool if q.goal != 1)  # the middle one is nearest
    belief = ObserverBelief.from_prior(seed=0, count=300)  # of the three cues
    features = np.array([q.features[:, :3] for q in pool])
    rng = np.random.default_rng(0)
    chosen = choose_query(belief, features, {5}, True, rng, "mi")
    gain = mutual_information(belief, features)
    gain[5] = -np.inf
    assert chosen == int(np.argmax(gain))
    assert choose_query(belief, features, set(range(len(pool) - 1)), False, rng) == len(pool) - 1
    with pytest.raises(ValueError, match="every query"):
        choose_query(belief, features, set(range(len(pool))), False, rng)


def test_a_query_session_refuses_an_answered_query():
    session = QuerySession(_pool(), ObserverBelief.from_prior(seed=0, count=200, cues=8), seed=0)
    index = session.next_query()
    session.record(index, 0)
    assert session.next_query() != index
    with pytest.raises(ValueError, match="answered already"):
        session.record(index, 1)


def test_snippet_schedules_start_neutral_and_end_on_a_top_grasp():
    times, positions = _line(0)
    snippet = snippet_for(LAYOUT, times, positions, 2, 1)
    assert isinstance(snippet, Snippet)
    np.testing.assert_allclose(snippet.approach[[0, -1]], [DOWN, DOWN], atol=1e-12)
    assert snippet.aperture[0] == OPEN
    assert snippet.aperture[-1] == pytest.approx(LAYOUT.preshapes[1])
    np.testing.assert_allclose(np.linalg.norm(snippet.approach, axis=1), 1.0)


def test_a_press_when_sure_is_not_sure_at_each_checkpoint_before_it_then_the_guess():
    pool = _pool()
    query = next(q for q in pool if q.stop == PRESS_STOP)
    times = query.snippet.times  # 21 samples over 3 s
    assert checkpoints(len(times)) == [4, 7, 10, 13, 20]
    features = bank_features(LAYOUT, query.snippet)
    at_checkpoint = press_features(LAYOUT, query, float(times[10]))
    np.testing.assert_array_equal(at_checkpoint, features[[4, 7, 10]])
    between = press_features(LAYOUT, query, float(times[11]) + 0.01)  # seen up to sample 11
    np.testing.assert_array_equal(between, features[[4, 7, 10, 11]])
    np.testing.assert_array_equal(press_features(LAYOUT, query, 0.0), features[[0]])
    observations = answer_observations(at_checkpoint, 2)
    assert [a for _, a in observations] == [3, 3, 2]  # not sure, not sure, goal 2
    belief = ObserverBelief.from_prior(seed=0, count=100, cues=8)
    expected = np.zeros(100)
    for k, answer in ((4, 3), (7, 3), (10, 2)):
        expected += np.log(answer_probabilities(features[k], belief.particles)[:, answer])
    np.testing.assert_allclose(belief.likelihood(observations), expected)
    ((single, answer),) = answer_observations(features[10], 1)  # a guess at a stop
    np.testing.assert_array_equal(single, features[10])
    assert answer == 1


def test_a_press_session_asks_one_query_per_motion():
    pool = _pool()
    session = QuerySession(pool, ObserverBelief.from_prior(seed=0, count=200, cues=8), press=True)
    assert session.available == len(pool) // 4
    for _ in range(5):
        index = session.next_query()
        assert pool[index].stop == PRESS_STOP
        session.record(index, 3, press_features(LAYOUT, pool[index], 1.0))
    assert len(session.asked) == 5
