"""A version's belief rebuilt from stored guesses: its lineage walked up the parents, its
guesses replayed in order (what the legibility service and offline evaluation both do)."""

import numpy as np

from learners.legibility.committee import Committee, padded, replay_guesses
from learners.legibility.observer_belief import (
    answer_observations,
    lineage,
    user_seed,
)

PARENTS = {1: None, 2: 1, 3: 2, 4: 1}  # 4 branched off 1: a rollback to 1, then a new guess


def _guesses() -> list[dict]:
    """One guess made by each version, in the order stored (4's before 3's); the last is a
    press when sure (two checkpoints, then the press)."""
    rng = np.random.default_rng(0)
    made = [(1, (3, 8), 0), (2, (3, 8), 3), (4, (3, 8), 2), (3, (3, 3, 8), 1)]
    return [
        {"model_version": v, "features": rng.normal(scale=2.0, size=shape), "answer": answer}
        for v, shape, answer in made
    ]


def test_a_lineage_is_a_version_and_its_ancestors_and_leaves_other_branches_out():
    assert lineage(PARENTS, 3) == {1, 2, 3}
    assert lineage(PARENTS, 4) == {1, 4}
    assert lineage(PARENTS, 1) == {1}
    assert lineage(PARENTS, None) == set()


def _state(committee: Committee) -> np.ndarray:
    """All a committee holds: each member's particles and their weights (a resample zeroes
    the weights), and the members' evidence."""
    rows = []
    for belief in committee.beliefs.values():
        theta = belief.particles
        rows += [theta.weights.ravel(), theta.beta, theta.threshold, belief.log_weights]
    return np.concatenate([*rows, committee.log_evidence])


def test_replaying_a_lineage_is_updating_the_prior_by_hand_with_its_guesses_in_order():
    guesses = _guesses()
    by_hand = Committee.from_prior(user_seed("ann"))
    for guess in guesses:
        if guess["model_version"] in (1, 2, 3):
            by_hand.update(answer_observations(guess["features"], guess["answer"]))
    replayed = replay_guesses("ann", guesses, lineage(PARENTS, 3))
    np.testing.assert_array_equal(_state(replayed), _state(by_hand))
    with_branch = replay_guesses("ann", guesses, {1, 2, 3, 4})  # the branch's guess counts
    assert not np.array_equal(_state(with_branch), _state(replayed))
    prior = Committee.from_prior(user_seed("ann"))
    np.testing.assert_array_equal(_state(replay_guesses("ann", guesses, set())), _state(prior))


def test_a_guess_stored_with_the_three_cues_replays_with_the_others_at_zero():
    rng = np.random.default_rng(1)
    three = {"model_version": 1, "features": rng.normal(size=(3, 3)), "answer": 1}
    eight = {**three, "features": padded(three["features"])}
    assert eight["features"].shape == (3, 8) and not eight["features"][:, 3:].any()
    np.testing.assert_array_equal(
        _state(replay_guesses("bo", [three], {1})), _state(replay_guesses("bo", [eight], {1}))
    )
