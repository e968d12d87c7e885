"""A population prior over how people read motion, learned from every other user's guesses
(empirical Bayes).

Each user's posterior (their guesses replayed from the flat prior, learners/legibility/
committee.py) is summarised by DRAWN_PER_USER particles drawn by weight, per member of the
committee. A new user's prior is the mixture of the other users' draws, with FLAT_SHARE of
its particles still from the flat prior, so that a user unlike anyone seen before can still
be fitted. The mixture is a nonparametric estimate of the population's distribution of
theta: it keeps what users share (most read the path; few read the fit) without assuming a
family for it.

A fitted prior is a plain dict (`fit`) that a store can version like any model; `prior_of`
turns it back into each member's particles. Pure numpy.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from learners.legibility.committee import Committee
from learners.legibility.observer import Theta
from learners.legibility.observer_belief import PARTICLES, ObserverBelief

DRAWN_PER_USER = 100  # of a user's posterior, per member, into the others' prior
MAX_ROWS = 2000  # per member in a fitted prior: draws kept evenly across users beyond this
FLAT_SHARE = 0.25  # of a population prior's particles drawn from the flat prior still


def drawn(belief: ObserverBelief, count: int, rng: np.random.Generator) -> np.ndarray:
    """`count` particles of a belief drawn by their weights, as rows (weights, beta, tau)."""
    pick = rng.choice(len(belief.weights), size=count, p=belief.weights)
    return belief.particles.rows()[pick]


def posterior_rows(committee: Committee, seed: int) -> dict[str, np.ndarray]:
    """A user's posterior as DRAWN_PER_USER rows per member (each member's from the seed)."""
    return {
        name: drawn(belief, DRAWN_PER_USER, np.random.default_rng(seed))
        for name, belief in committee.beliefs.items()
    }


def mixture(others: Sequence[np.ndarray], cues: int, seed: int, count: int = PARTICLES) -> Theta:
    """`count` particles: the other users' rows resampled, with a FLAT_SHARE of the flat
    prior's (`cues` wide)."""
    rng = np.random.default_rng([seed, 31])
    pooled = np.vstack(others)
    flat = round(FLAT_SHARE * count)
    rows = pooled[rng.choice(len(pooled), size=count - flat, replace=True)]
    if rows.shape[1] != cues + 2:
        raise ValueError(f"rows are not {cues} weights, beta and tau")
    wide = ObserverBelief.from_prior(seed, count=flat, cues=cues).particles
    theta = Theta.of_rows(np.vstack([rows, wide.rows()]))
    weights = theta.weights / theta.weights.sum(axis=1, keepdims=True)
    return Theta(weights, theta.beta, theta.threshold)


def fit(users: Mapping[str, Mapping[str, np.ndarray]], widths: Mapping[str, int]) -> dict:
    """A population prior from users' posterior rows (`posterior_rows`), as JSON-ready
    params: per member, at most MAX_ROWS rows (every user's share kept alike)."""
    if not users:
        raise ValueError("a population prior needs at least one user's guesses")
    keep = max(1, MAX_ROWS // len(users))
    members = {}
    for name, width in widths.items():
        rows = [np.asarray(r[name])[:keep] for r in users.values()]
        if any(r.shape[1] != width + 2 for r in rows):
            raise ValueError(f"member {name!r}: rows are not {width} weights, beta and tau")
        members[name] = np.round(np.vstack(rows), 6).tolist()
    return {"members": members, "widths": dict(widths), "users": sorted(users)}


def prior_of(params: Mapping, seed: int, count: int = PARTICLES) -> dict[str, Theta]:
    """Each member's prior particles from a fitted prior's params."""
    return {
        name: mixture([np.asarray(rows, dtype=float)], int(params["widths"][name]), seed, count)
        for name, rows in params["members"].items()
    }


def committee_from(params: Mapping | None, seed: int) -> Committee:
    """A user's committee at the start: from a fitted population prior, or (None) the flat
    one. Each member's particles and moves draw from the seed, as Committee.from_prior."""
    if params is None:
        return Committee.from_prior(seed)
    priors = prior_of(params, seed)
    return Committee({n: ObserverBelief(t, seed + k) for k, (n, t) in enumerate(priors.items())})
