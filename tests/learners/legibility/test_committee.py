import numpy as np
import pytest

from learners.legibility.committee import Committee
from learners.legibility.observer import Theta, answer_probabilities
from learners.legibility.observer_belief import ObserverBelief
from learners.legibility.queries import (
    TARGETS,
    choose_query,
    information,
    mutual_information,
    predictive_information,
)

GOALS = 3


def _stops(count: int, seed: int) -> np.ndarray:
    """Random stops' features over the bank's eight cues: (count, G, 8)."""
    return np.random.default_rng(seed).normal(0.0, 1.0, size=(count, GOALS, 8))


def _answers(theta: Theta, stops: np.ndarray, seed: int) -> list[int]:
    rng = np.random.default_rng(seed)
    p = answer_probabilities(stops, theta)[0]
    return [int(rng.choice(p.shape[-1], p=row)) for row in p]


def _fed(theta: Theta, seed: int = 0, count: int = 40) -> Committee:
    committee = Committee.from_prior(seed, count=1000)
    stops = _stops(count, seed + 1)
    for stop, answer in zip(stops, _answers(theta, stops, seed + 2), strict=True):
        committee.update([(stop, answer)])
    return committee


def test_an_observer_of_the_three_cues_hands_the_evidence_to_the_small_model():
    three = Theta(np.array([0.6, 0.3, 0.1, 0, 0, 0, 0, 0]), np.array(8.0), np.array(0.4))
    assert _fed(three).model_weights["cues"] > 0.8


def test_an_observer_who_reads_heading_alone_hands_it_to_the_bank():
    heading = Theta(np.array([0, 0, 0, 1.0, 0, 0, 0, 0]), np.array(8.0), np.array(0.4))
    committee = _fed(heading)
    assert committee.model_weights["bank"] > 0.99
    assert int(np.argmax(committee.mean().weights)) == 3


def test_the_evidence_is_the_product_of_the_predictives_before_each_answer():
    committee = Committee.from_prior(3, count=300)
    stops = _stops(5, 4)
    expected = np.zeros(2)
    for stop in stops:
        before = {
            n: b.predictive(stop[..., : committee.widths[n]]) for n, b in committee.beliefs.items()
        }
        committee.update([(stop, 1)])
        expected += np.log([before["cues"][1], before["bank"][1]])
    assert np.allclose(committee.log_evidence, expected)


def test_the_committee_predicts_the_evidence_weighted_mixture_of_its_cloud():
    committee = _fed(Theta(np.full(8, 1 / 8), np.array(5.0), np.array(0.5)), count=10)
    stops = _stops(6, 9)
    weights, p = committee.table(stops)
    assert weights.sum() == pytest.approx(1.0)
    mixture = (p @ weights).T
    assert np.allclose(mixture, committee.predictive(stops), atol=1e-5)  # float32
    drawn_weights, drawn = committee.table(stops, 400)
    assert drawn.shape == (GOALS + 1, 6, 400) and np.allclose(drawn_weights, 1 / 400)
    drawn_mixture = (drawn @ drawn_weights).T
    assert np.allclose(drawn_mixture, committee.predictive(stops), atol=0.05)


def test_a_stop_with_fewer_cues_than_a_member_reads_is_refused():
    with pytest.raises(ValueError, match="reads 8 cues"):
        Committee.from_prior(0, count=10).predictive(np.zeros((GOALS, 3)))


def _enumerated_epig(weights, candidates, targets):
    """I(a_q; a_x) by summing over every (particle, answer, answer), then the mean over x;
    the probabilities answers first and particles last, (A, N, M), as a table gives them."""
    candidates, targets = candidates.transpose(2, 1, 0), targets.transpose(2, 1, 0)
    out = np.zeros(candidates.shape[1])
    for n in range(candidates.shape[1]):
        for t in range(targets.shape[1]):
            joint = np.zeros((candidates.shape[2], targets.shape[2]))
            for m, w in enumerate(weights):
                joint += w * np.outer(candidates[m, n], targets[m, t])
            independent = np.outer(joint.sum(axis=1), joint.sum(axis=0))
            out[n] += np.sum(joint * np.log(joint / independent)) / targets.shape[1]
    return out


def test_the_predictive_information_matches_an_enumeration_on_a_tiny_pool():
    rng = np.random.default_rng(5)
    weights = rng.dirichlet(np.ones(4))
    # 3 answers at 5 candidates, 4 answers at 6 targets, under 4 particles
    candidates = rng.dirichlet(np.ones(3), size=(5, 4)).transpose(2, 0, 1)
    targets = rng.dirichlet(np.ones(4), size=(6, 4)).transpose(2, 0, 1)
    gain = predictive_information(weights, candidates, targets)
    assert np.allclose(gain, _enumerated_epig(weights, candidates, targets), rtol=1e-4, atol=1e-6)
    assert np.all(gain >= -1e-6)
    one = np.array([1.0])
    alone = predictive_information(one, candidates[..., :1], targets[..., :1])
    assert np.allclose(alone, 0.0, atol=1e-6)


def test_the_committee_rule_picks_the_enumerated_best_of_a_tiny_pool():
    """Over the committee's whole cloud (both members' particles, each weighed by its
    member's evidence), the chosen stop is the one an enumeration ranks first."""
    committee = _fed(Theta(np.array([0.5, 0, 0, 0.5, 0, 0, 0, 0]), np.array(6.0), np.array(0.5)))
    pool = _stops(6, 11)
    assert len(pool) <= TARGETS  # every stop is a target
    weights, p = committee.table(pool)
    best = int(np.argmax(_enumerated_epig(weights, p, p)))
    cloud = Committee(committee.beliefs, committee.log_evidence)
    chosen = choose_query(cloud, pool, set(), True, np.random.default_rng(0), "epig")
    gains = _enumerated_epig(weights, p, p)
    assert chosen == best or gains[chosen] >= 0.97 * gains[best]  # the drawn cloud's estimate


def test_the_power_rule_draws_each_stop_in_proportion_to_its_predictive_information():
    """epig-power: a query drawn with probability EPIG / sum EPIG (power acquisition, beta
    1), so the stops the committee disagrees on most are asked most, and none is certain."""
    committee = _fed(Theta(np.array([0.5, 0, 0, 0.5, 0, 0, 0, 0]), np.array(6.0), np.array(0.5)))
    pool = _stops(6, 11)
    weights, p = committee.table(pool)
    gains = np.maximum(_enumerated_epig(weights, p, p), 0.0)
    cloud = Committee(committee.beliefs, committee.log_evidence)
    rng = np.random.default_rng(3)
    draws = [choose_query(cloud, pool, set(), True, rng, "epig-power") for _ in range(300)]
    counts = np.bincount(draws, minlength=len(pool)) / len(draws)
    assert np.abs(counts - gains / gains.sum()).max() < 0.08
    assert len(set(draws)) > 1


def test_information_over_a_table_is_the_mutual_information():
    belief = ObserverBelief.from_prior(2, count=500)
    stops = _stops(7, 3)[..., :3]
    assert np.allclose(
        information(*belief.table(stops)), mutual_information(belief, stops), atol=1e-4
    )


def test_an_unknown_rule_is_refused():
    with pytest.raises(ValueError, match="unknown query rule"):
        choose_query(
            ObserverBelief.from_prior(0, count=10),
            _stops(3, 0)[..., :3],
            set(),
            True,
            np.random.default_rng(0),
            "entropy",
        )
