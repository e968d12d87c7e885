"""The population prior in the store: fitted from every user's stored guesses
(learners/legibility/population.py), versioned as the observer model of the store's user
POPULATION, a name no participant can have (protocols/keys.py: names do not start with `@`).
`assist models history --user @population --kind observer` lists its versions and `assist
models rollback` makes an earlier one current again, like any model.

A user's first guessing session starts from the current version (the legibility service),
and every observer version of theirs says which prior its lineage began from
(`prior_version`, None for the flat one), so a refit does not change what an existing user's
belief is: their guesses are always replayed from the prior they began with.
"""

from __future__ import annotations

import numpy as np

from learners.legibility.committee import MEMBERS, Committee, replay_guesses
from learners.legibility.observer_belief import answer_observations, lineage, user_seed
from learners.legibility.population import committee_from, fit, posterior_rows
from protocols.messages import OBSERVER
from services.store import Store, StoreError

POPULATION = "@population"


def current_prior(store: Store) -> tuple[dict | None, int | None]:
    """The current population prior's params and version; (None, None) when none is fitted."""
    try:
        model = store.model(POPULATION, OBSERVER)
    except StoreError:
        return None, None
    return model["params"], model["version"]


def prior_params(store: Store, version: int | None) -> dict | None:
    """A population prior version's params (None: the flat prior)."""
    return None if version is None else store.model(POPULATION, OBSERVER, version)["params"]


def user_lineage(store: Store, user: str) -> tuple[list[dict], set[int], int | None, int | None]:
    """A user's guesses, the versions of their current lineage, the current version and the
    population prior version it began from (all empty or None for a user without one)."""
    if user not in store.users():
        return [], set(), None, None
    try:
        current = store.model(user, OBSERVER)
    except StoreError:
        return store.guesses(user), set(), None, None
    history = store.history(user, OBSERVER)
    parents = {m["version"]: m["params"].get("parent") for m in history}
    versions = lineage(parents, current["version"])
    return store.guesses(user), versions, current["version"], current["params"].get("prior_version")


def user_belief(store: Store, user: str) -> tuple[Committee, int | None, int | None]:
    """A user's committee now, its observer model version and the prior version it began
    from: a user without a version starts from the current population prior."""
    guesses, versions, current, began = user_lineage(store, user)
    if current is None:
        params, began = current_prior(store)
        return committee_from(params, user_seed(user)), None, began
    start = committee_from(prior_params(store, began), user_seed(user))
    return replay_guesses(user, guesses, versions, start), current, began


def flat_posteriors(store: Store) -> dict[str, dict[str, np.ndarray]]:
    """Every user's posterior rows from the flat prior (their current lineage's guesses):
    what a population prior is fitted on, with no prior fitted before in it."""
    out = {}
    for user in store.users():
        guesses, versions, current, _ = user_lineage(store, user)
        if current is None or not any(g["model_version"] in versions for g in guesses):
            continue
        out[user] = posterior_rows(replay_guesses(user, guesses, versions), user_seed(user))
    return out


def sequential_log_loss(user: str, guesses: list[dict], versions: set[int], start) -> float:
    """The mean log-loss of a user's answers, each predicted before it was taken in, from
    `start`: how well a prior (and what it learned along the way) expected this user."""
    losses = []
    committee = start
    for guess in guesses:
        if guess["model_version"] not in versions:
            continue
        observations = answer_observations(np.asarray(guess["features"]), guess["answer"])
        for features, answer in observations:
            p = committee.predictive(np.asarray(features))
            losses.append(-float(np.log(p[answer])))
        committee.update(observations)
    return float(np.mean(losses)) if losses else float("nan")


def fit_prior(store: Store) -> dict:
    """Fit a population prior on every user with guesses, save it as the next version and
    say how it does: each user's answers predicted from the flat prior and from the prior
    fitted without them (leave one user out)."""
    posteriors = flat_posteriors(store)
    if not posteriors:
        raise StoreError("no user has stored guesses: nothing to fit a population prior on")
    params = fit(posteriors, MEMBERS)
    scores = {}
    for user in posteriors:
        guesses, versions, _, _ = user_lineage(store, user)
        others = {u: r for u, r in posteriors.items() if u != user}
        flat = sequential_log_loss(user, guesses, versions, committee_from(None, user_seed(user)))
        row = {"flat": flat, "guesses": sum(g["model_version"] in versions for g in guesses)}
        if others:
            start = committee_from(fit(others, MEMBERS), user_seed(user))
            row["population"] = sequential_log_loss(user, guesses, versions, start)
        scores[user] = row
    _, parent = current_prior(store)
    guesses = sum(r["guesses"] for r in scores.values())
    version = store.save_model(
        POPULATION,
        OBSERVER,
        {**params, "parent": parent},
        {"users": len(posteriors), "guesses": guesses, "leave_one_out": scores},
    )
    return {"version": version, "users": len(posteriors), "guesses": guesses, "scores": scores}
