"""A belief over an observer's parameters theta, from their guesses.

Weighted particles with exact Bayes updates: each answer multiplies every particle's weight
by its likelihood under that particle (learners/legibility/observer.py). When the effective
sample size falls below half the particles, they are resampled (systematic) and moved by a Liu-West
kernel in unconstrained coordinates (additive log-ratio of the cue weights, log beta, logit tau),
which keeps the cloud's mean and spread and gives the particles room to follow the data.
Everything random draws from the belief's own seeded generator, so the same seed and answers
give the same belief.

An answer is a list of observations (features of one stop, answer index): a guess at a stop
the robot chose is one; "press when sure" is "not sure" at every checkpoint before the press
and the guess at the press. A version's belief is its lineage's guesses replayed in order
from the user's prior (`lineage`; learners/legibility/committee.py `replay_guesses`).
"""

from __future__ import annotations

import zlib
from collections.abc import Mapping, Sequence

import numpy as np

from learners.legibility.observer import CUES, Theta, answer_probabilities, answer_table

PARTICLES = 2000
BETA_RANGE = (1.0, 60.0)  # the prior's rationality, log-uniform
THRESHOLD_RANGE = (0.2, 0.9)  # the prior's "not sure" threshold, uniform
RESAMPLE_BELOW = 0.5  # of the particles: the effective sample size that triggers a move
SHRINK = 0.15  # Liu-West h: the kernel's share of the cloud's spread

Observation = tuple[np.ndarray, int]  # (features (G, 3), answer index; G is "not sure")


def user_seed(user: str) -> int:
    """A user's belief draws its particles from this seed: the same user, the same belief
    (the legibility service's, and offline evaluation's replay of it)."""
    return zlib.crc32(user.encode())


def answer_observations(features: np.ndarray, answer: int) -> list[Observation]:
    """An answer's observations: features (G, 3) of the stop it was given at; or (n, G, 3)
    for "press when sure", the checkpoints before the press (each one "not sure") and the
    press, the answer given there."""
    features = np.asarray(features, dtype=float)
    if features.ndim == 2:
        return [(features, answer)]
    goals = features.shape[1]
    return [(f, goals) for f in features[:-1]] + [(features[-1], answer)]


def systematic(weights: np.ndarray, count: int, offset: float = 0.5) -> np.ndarray:
    """`count` indices drawn by `weights` (systematic resampling at a fixed offset: the
    same weights, the same draw)."""
    positions = (offset + np.arange(count)) / count
    return np.minimum(np.searchsorted(np.cumsum(weights), positions), len(weights) - 1)


def prior(count: int, rng: np.random.Generator, cues: int = len(CUES)) -> Theta:
    """Cue weights uniform on the simplex, beta log-uniform, the threshold uniform."""
    weights = rng.dirichlet(np.ones(cues), size=count)
    beta = np.exp(rng.uniform(*np.log(BETA_RANGE), size=count))
    threshold = rng.uniform(*THRESHOLD_RANGE, size=count)
    return Theta(weights, beta, threshold)


def _unconstrained(theta: Theta) -> np.ndarray:
    logs = np.log(np.maximum(theta.weights, 1e-12))
    tau = np.clip(theta.threshold, 1e-6, 1 - 1e-6)
    logit = np.log(tau) - np.log1p(-tau)
    return np.column_stack([logs[:, :-1] - logs[:, -1:], np.log(theta.beta), logit])


def _constrained(z: np.ndarray) -> Theta:
    ratios = np.column_stack([z[:, :-2], np.zeros(len(z))])  # the cues' log-ratios, then 0
    ratios = np.exp(ratios - ratios.max(axis=1, keepdims=True))
    tau = 1.0 / (1.0 + np.exp(-z[:, -1]))
    return Theta(ratios / ratios.sum(axis=1, keepdims=True), np.exp(z[:, -2]), tau)


class ObserverBelief:
    """Weighted particles over theta; `update` with each answer."""

    def __init__(self, particles: Theta, seed: int = 0, log_weights: np.ndarray | None = None):
        self.particles = particles.batch()
        count = len(self.particles.beta)
        self.log_weights = np.zeros(count) if log_weights is None else np.array(log_weights)
        self.rng = np.random.default_rng(seed)
        self.resamples = 0

    @classmethod
    def from_prior(
        cls, seed: int = 0, count: int = PARTICLES, cues: int = len(CUES)
    ) -> ObserverBelief:
        rng = np.random.default_rng([seed, 0])
        return cls(prior(count, rng, cues), seed=seed)

    @property
    def weights(self) -> np.ndarray:
        w = np.exp(self.log_weights - self.log_weights.max())
        return w / w.sum()

    @property
    def effective_size(self) -> float:
        w = self.weights
        return float(1.0 / np.sum(w * w))

    def likelihood(self, observations: Sequence[Observation]) -> np.ndarray:
        """Each particle's probability of all the observations: (M,)."""
        log_p = np.zeros(len(self.log_weights))
        for features, answer in observations:
            p = answer_probabilities(np.asarray(features), self.particles)
            log_p += np.log(p[:, answer])
        return log_p

    def update(self, observations: Sequence[Observation]) -> float:
        """Bayes' rule with one answer (its observations), then a move where too few
        particles carry the weight. Returns the log probability the belief gave the answer
        before it (its evidence: learners/legibility/committee.py)."""
        for features, answer in observations:
            goals = np.asarray(features).shape[0]
            if not 0 <= answer <= goals:
                raise ValueError(f"answer {answer} is not one of {goals} goals or not sure")
        before = self.log_weights - self.log_weights.max()
        posterior = before + self.likelihood(observations)
        top = float(posterior.max())
        evidence = top + float(np.log(np.sum(np.exp(posterior - top))))
        evidence -= float(np.log(np.sum(np.exp(before))))  # the weights, normalised
        self.log_weights = posterior - top
        if self.effective_size < RESAMPLE_BELOW * len(self.log_weights):
            self._resample_move()
        return evidence

    def _resample_move(self) -> None:
        count = len(self.log_weights)
        w = self.weights
        index = systematic(w, count, self.rng.random())
        z = _unconstrained(self.particles)
        mean = w @ z
        spread = np.sqrt(np.maximum(w @ (z - mean) ** 2, 1e-12))
        shrink = np.sqrt(1.0 - SHRINK**2)
        moved = shrink * z[index] + (1.0 - shrink) * mean
        moved += SHRINK * spread * self.rng.standard_normal(moved.shape)
        self.particles = _constrained(moved)
        self.log_weights = np.zeros(count)
        self.resamples += 1

    def predictive(self, features: np.ndarray) -> np.ndarray:
        """The posterior predictive P(answer) for stops' features (..., G, 3): (..., G + 1)."""
        p = answer_probabilities(np.asarray(features), self.particles)
        return np.tensordot(self.weights, p, axes=1)

    def table(
        self, features: np.ndarray, count: int | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """The particles' weights (M,) and answer probabilities (G + 1, N, M) for stops'
        features (N, G, C): what a query rule weighs (learners/legibility/queries.py,
        `answer_table`). Given `count`, that many particles drawn by weight (`systematic`),
        each weighing the same."""
        if count is None:
            return self.weights, answer_table(features, self.particles)
        pick = systematic(self.weights, count)
        theta = self.particles
        drawn = Theta(theta.weights[pick], theta.beta[pick], theta.threshold[pick])
        return np.full(count, 1.0 / count), answer_table(features, drawn)

    def mean(self) -> Theta:
        """The posterior mean of the cue weights and the threshold, beta's geometric mean."""
        w = self.weights
        return Theta(
            w @ self.particles.weights,
            np.exp(w @ np.log(self.particles.beta)),
            w @ self.particles.threshold,
        )


def lineage(parents: Mapping[int, int | None], version: int | None) -> set[int]:
    """A version and its ancestors (`parents`: each version's parent, None for a root): the
    versions whose guesses make its belief, so a branch rolled back from is left out."""
    out = set()
    while version is not None:
        out.add(version)
        version = parents.get(version)
    return out
