"""Scoring a goal predictor on recorded episodes, for offline evaluation of stored models
(issue 16): every figure from a belief over the goals at each tick of an episode whose true
goal is known, and a paired bootstrap for comparing two predictors on the same episodes.

    mean_log_p         the mean over ticks of log P(true goal): the log-likelihood per tick
    accuracy_by_seen   top-1 accuracy in BINS bins of the fraction of the motion seen (the
                       abstract's fig. 3, aggregated)
    settled_at         t_c (learners/transparency.py)
    brier              the mean over ticks of sum_g (P(g) - [g = true])^2
    calibration_error  expected calibration error of the top goal's probability: |accuracy -
                       confidence| in BINS confidence bins, weighted by their ticks
"""

from __future__ import annotations

import numpy as np

from learners.transparency import settled_fraction

BINS = 10
BOOTSTRAP = 2000
FLOOR = 1e-12  # a probability of 0 counts as this in the log


def _checked(posterior: np.ndarray, goal: int) -> np.ndarray:
    posterior = np.asarray(posterior, dtype=float)
    if posterior.ndim != 2 or not 0 <= goal < posterior.shape[1] or not len(posterior):
        raise ValueError(f"need a (ticks > 0, goals) belief and a goal among them, got {goal}")
    return posterior


def mean_log_p(posterior: np.ndarray, goal: int) -> float:
    posterior = _checked(posterior, goal)
    return float(np.mean(np.log(np.maximum(posterior[:, goal], FLOOR))))


def accuracy_by_seen(posterior: np.ndarray, goal: int, bins: int = BINS) -> list[float]:
    """Top-1 accuracy over the ticks whose fraction of the motion seen falls in each of
    `bins` equal bins (a bin no tick falls in: nan)."""
    posterior = _checked(posterior, goal)
    ticks = len(posterior)
    seen = (np.arange(ticks) + 1) / ticks
    which = np.minimum((seen * bins - 1e-9).astype(int), bins - 1)
    right = posterior.argmax(axis=1) == goal
    return [
        float(right[which == b].mean()) if np.any(which == b) else float("nan") for b in range(bins)
    ]


def settled_at(posterior: np.ndarray, goal: int) -> float:
    posterior = _checked(posterior, goal)
    return settled_fraction(posterior.argmax(axis=1) == goal)


def brier(posterior: np.ndarray, goal: int) -> float:
    posterior = _checked(posterior, goal)
    truth = np.zeros_like(posterior)
    truth[:, goal] = 1.0
    return float(np.mean(np.sum((posterior - truth) ** 2, axis=1)))


def calibration_error(posteriors: list[np.ndarray], goals: list[int], bins: int = BINS) -> float:
    """Expected calibration error of the top goal's probability over many episodes' ticks."""
    confidence, right = [], []
    for posterior, goal in zip(posteriors, goals, strict=True):
        posterior = _checked(posterior, goal)
        confidence.append(posterior.max(axis=1))
        right.append(posterior.argmax(axis=1) == goal)
    conf, hit = np.concatenate(confidence), np.concatenate(right)
    which = np.minimum((conf * bins).astype(int), bins - 1)
    error = 0.0
    for b in range(bins):
        inside = which == b
        if np.any(inside):
            error += inside.mean() * abs(hit[inside].mean() - conf[inside].mean())
    return float(error)


def paired_bootstrap(
    differences: np.ndarray, seed: int = 0, rounds: int = BOOTSTRAP
) -> tuple[float, float, float]:
    """The mean of per-episode differences (a - b) and its 95% percentile interval, episodes
    resampled with replacement: (mean, low, high). Deterministic for a seed."""
    differences = np.asarray(differences, dtype=float)
    if differences.ndim != 1 or not len(differences):
        raise ValueError("need one difference per episode, at least one")
    rng = np.random.default_rng(seed)
    picks = rng.integers(len(differences), size=(rounds, len(differences)))
    means = differences[picks].mean(axis=1)
    low, high = np.percentile(means, [2.5, 97.5])
    return float(differences.mean()), float(low), float(high)
