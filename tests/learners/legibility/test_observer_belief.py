"""A version's belief rebuilt from stored guesses: its lineage walked up the parents, its
guesses replayed in order (what the legibility service and offline evaluation both do)."""

import numpy as np

from learners.legibility.observer_belief import (
    ObserverBelief,
    answer_observations,
    lineage,
    replay_guesses,
    user_seed,
)

PARENTS = {1: None, 2: 1, 3: 2, 4: 1}  # 4 branched off 1: a rollback to 1, then a new guess


def _guesses() -> list[dict]:
    """One guess made by each version, in the order stored (4's before 3's); the last is a
    press when sure (two checkpoints, then the press)."""
    rng = np.random.default_rng(0)
    made = [(1, (3, 3), 0), (2, (3, 3), 3), (4, (3, 3), 2), (3, (3, 3, 3), 1)]
    return [
        {"model_version": v, "features": rng.normal(scale=2.0, size=shape), "answer": answer}
        for v, shape, answer in made
    ]


def test_a_lineage_is_a_version_and_its_ancestors_and_leaves_other_branches_out():
    assert lineage(PARENTS, 3) == {1, 2, 3}
    assert lineage(PARENTS, 4) == {1, 4}
    assert lineage(PARENTS, 1) == {1}
    assert lineage(PARENTS, None) == set()


def _state(belief: ObserverBelief) -> np.ndarray:
    """All a belief holds: its particles and their weights (a resample zeroes the weights)."""
    theta = belief.particles
    return np.column_stack([theta.weights, theta.beta, theta.threshold, belief.log_weights])


def test_replaying_a_lineage_is_updating_the_prior_by_hand_with_its_guesses_in_order():
    guesses = _guesses()
    by_hand = ObserverBelief.from_prior(user_seed("ann"))
    for guess in guesses:
        if guess["model_version"] in (1, 2, 3):
            by_hand.update(answer_observations(guess["features"], guess["answer"]))
    replayed = replay_guesses("ann", guesses, lineage(PARENTS, 3))
    np.testing.assert_array_equal(_state(replayed), _state(by_hand))
    with_branch = replay_guesses("ann", guesses, {1, 2, 3, 4})  # the branch's guess counts
    assert not np.array_equal(_state(with_branch), _state(replayed))
    prior = ObserverBelief.from_prior(user_seed("ann"))
    np.testing.assert_array_equal(_state(replay_guesses("ann", guesses, set())), _state(prior))
