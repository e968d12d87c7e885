"""The population prior in the store: fitted on every user's guesses, versioned and rolled
back like any model; a user's belief always replayed from the prior it began from."""

import subprocess
import sys

import numpy as np
import pytest

from learners.legibility.committee import MEMBERS, replay_guesses
from learners.legibility.observer_belief import user_seed
from learners.legibility.population import committee_from, fit
from services.population import (
    POPULATION,
    current_prior,
    fit_prior,
    flat_posteriors,
    sequential_log_loss,
    user_belief,
    user_lineage,
)
from services.store import Store, StoreError

ROOT = __import__("pathlib").Path(__file__).resolve().parents[2]


def _guesses(store: Store, user: str, count: int, seed: int, prior_version=None) -> None:
    """`count` guesses of one user, each made a version from the last, answered as a reader
    of the heading cue alone (the bank's fourth) would."""
    rng = np.random.default_rng(seed)
    parent = None
    for index in range(count):
        features = rng.normal(0.0, 1.0, (3, 8))
        guess = {
            "user": user,
            "session": "g",
            "query_index": index,
            "query": {"goal": 0, "stop": 0.5},
            "features": features.tolist(),
            "answer": int(np.argmax(features[:, 3])),
            "confidence": 0.8,
            "pressed_at": None,
        }
        params = {"parent": parent, "prior_version": prior_version}
        parent = store.add_guess(guess, params, {})


def _store(path) -> Store:
    store = Store(path)
    for k, user in enumerate(("ann", "bo", "cy")):
        _guesses(store, user, 6, k)
    return store


def test_a_population_prior_is_fitted_saved_and_rolled_back_like_any_model(tmp_path):
    with _store(tmp_path / "p.db") as store:
        assert current_prior(store) == (None, None)
        first = fit_prior(store)
        assert first["version"] == 1 and first["users"] == 3 and first["guesses"] == 18
        assert store.users() == ["ann", "bo", "cy"]  # the prior is no participant
        params, version = current_prior(store)
        assert version == 1 and params["users"] == ["ann", "bo", "cy"]
        assert params["parent"] is None
        second = fit_prior(store)
        assert second["version"] == 2 and current_prior(store)[0]["parent"] == 1
        store.rollback(POPULATION, "observer", 1)
        assert current_prior(store)[1] == 1
        assert [m["version"] for m in store.history(POPULATION, "observer")] == [1, 2]


def test_leaving_a_user_out_fits_on_the_others_guesses_alone(tmp_path):
    with _store(tmp_path / "p.db") as store:
        fitted = fit_prior(store)
        posteriors = flat_posteriors(store)
        guesses, versions, _, _ = user_lineage(store, "cy")
    without = fit({u: r for u, r in posteriors.items() if u != "cy"}, MEMBERS)
    assert without["users"] == ["ann", "bo"]
    expected = sequential_log_loss(
        "cy", guesses, versions, committee_from(without, user_seed("cy"))
    )
    assert fitted["scores"]["cy"]["population"] == pytest.approx(expected)
    # readers of one cue like each other: the others' prior expects cy better than flat
    assert fitted["scores"]["cy"]["population"] < fitted["scores"]["cy"]["flat"]


def test_a_new_user_starts_from_the_current_prior_and_an_old_one_from_where_it_began(tmp_path):
    with _store(tmp_path / "p.db") as store:
        before, _, began = user_belief(store, "ann")
        assert began is None  # ann's guesses were taken from the flat prior
        fit_prior(store)
        after, _, began_after = user_belief(store, "ann")
        assert began_after is None
        np.testing.assert_array_equal(before.log_evidence, after.log_evidence)
        new, version, began = user_belief(store, "dee")
        assert version is None and began == 1
        params, _ = current_prior(store)
        np.testing.assert_array_equal(
            new.beliefs["bank"].particles.beta,
            committee_from(params, user_seed("dee")).beliefs["bank"].particles.beta,
        )
        _guesses(store, "dee", 2, 9, prior_version=1)
        fit_prior(store)  # v2: dee's belief still replays from v1
        guesses, versions, _, _ = user_lineage(store, "dee")
        replayed = replay_guesses(
            "dee", guesses, versions, committee_from(params, user_seed("dee"))
        )
        belief, _, began = user_belief(store, "dee")
        assert began == 1
        np.testing.assert_array_equal(belief.log_evidence, replayed.log_evidence)


def test_fitting_with_no_guesses_says_so(tmp_path):
    with Store(tmp_path / "empty.db") as store, pytest.raises(StoreError, match="no user"):
        fit_prior(store)


def test_assist_eval_fits_the_prior_and_says_how_to_go_back(tmp_path):
    path = tmp_path / "p.db"
    _store(path).close()
    command = [sys.executable, "-m", "cli", "eval", "--db", str(path), "--kind", "observer"]
    for expected_version in (1, 2):
        done = subprocess.run([*command, "--fit-prior"], capture_output=True, text=True, cwd=ROOT)
        assert done.returncode == 0, done.stderr
        assert f"population prior v{expected_version}: 3 users, 18 guesses" in done.stdout
    assert "assist models rollback --user @population --kind observer --version 1" in done.stdout
    assert done.stdout.splitlines()[0].split()[:2] == ["user", "guesses"]
    wrong = subprocess.run(
        [sys.executable, "-m", "cli", "eval", "--db", str(path), "--fit-prior"],
        capture_output=True,
        text=True,
        cwd=ROOT,
    )
    assert wrong.returncode == 2 and "--kind observer" in wrong.stderr


def test_assist_models_lists_the_prior_and_rolls_it_back(tmp_path):
    path = tmp_path / "p.db"
    with _store(path) as store:
        fit_prior(store)
        fit_prior(store)
    models = [sys.executable, "-m", "cli", "models"]
    listed = subprocess.run(
        [*models, "list", "--db", str(path)], capture_output=True, text=True, cwd=ROOT
    )
    assert "population prior of 3 users, 18 guesses" in listed.stdout, listed.stdout
    rollback = ["rollback", "--db", str(path), "--user", POPULATION, "--kind", "observer"]
    back = subprocess.run(
        [*models, *rollback, "--version", "1"],
        capture_output=True,
        text=True,
        cwd=ROOT,
    )
    assert back.returncode == 0, back.stderr
    with Store(path) as store:
        assert current_prior(store)[1] == 1
