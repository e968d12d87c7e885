"""Scoring a goal predictor on recorded episodes, for offline evaluation of stored models
(issue 16): every figure from a belief over the goals at each tick of an episode whose true
goal is known, and a paired bootstrap for comparing two predictors on the same episodes.

    mean_log_p         the mean over ticks of log P(true goal): the log-likelihood per tick
    accuracy_by_seen   top-1 accuracy in BINS bins of the fraction of the motion seen (the
                       abstract's fig. 3, aggregated); a tie at the top earns its share
    settled_at         t_c (`settled_fraction`)
    brier              the mean over ticks of sum_g (P(g) - [g = true])^2
    calibration_error  expected calibration error of the top goal's probability: |accuracy -
                       confidence| in BINS confidence bins, weighted by their ticks

Observer models predict a guess (one of the goals, or "not sure"): `guess_scores` gives the
log-loss and whether the most probable answer was the one given.

Which version to make current (`recommend`): one whose per-episode gain in mean log P over
the default weights has a bootstrap interval above zero on at least MIN_EPISODES episodes it
had not seen (the current one if it has, or is too new to judge and newer than those).
"""

from __future__ import annotations

import numpy as np

BINS = 10
BOOTSTRAP = 2000
MIN_EPISODES = 5
FLOOR = 1e-12  # a probability of 0 counts as this in the log


def settled_fraction(correct: np.ndarray) -> float:
    """Fraction of the motion after which the prediction is right and stays right
    (0 if it was never wrong, 1 if it is wrong at the end): t_c."""
    if len(correct) == 0:
        return 1.0
    wrong = np.flatnonzero(~correct)
    if len(wrong) == 0:
        return 0.0
    return float(wrong[-1] + 1) / len(correct)


def _checked(posterior: np.ndarray, goal: int) -> np.ndarray:
    posterior = np.asarray(posterior, dtype=float)
    if posterior.ndim != 2 or not 0 <= goal < posterior.shape[1] or not len(posterior):
        raise ValueError(f"need a (ticks > 0, goals) belief and a goal among them, got {goal}")
    return posterior


def top_credit(posterior: np.ndarray, goal: int) -> np.ndarray:
    """Per tick, the credit for top-1: 1 when the goal alone is on top, 1/k when it ties with
    k - 1 others (a uniform belief earns chance, not the first goal's share), else 0."""
    top = posterior.max(axis=1, keepdims=True)
    tied = posterior >= top
    return tied[:, goal] / tied.sum(axis=1)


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
    right = top_credit(posterior, goal)
    return [
        float(right[which == b].mean()) if np.any(which == b) else float("nan") for b in range(bins)
    ]


def settled_at(posterior: np.ndarray, goal: int) -> float:
    """t_c, the goal counted right only when it alone is on top."""
    posterior = _checked(posterior, goal)
    return settled_fraction(top_credit(posterior, goal) == 1.0)


def brier(posterior: np.ndarray, goal: int) -> float:
    posterior = _checked(posterior, goal)
    truth = np.zeros_like(posterior)
    truth[:, goal] = 1.0
    return float(np.mean(np.sum((posterior - truth) ** 2, axis=1)))


def calibration_bins(confidence: np.ndarray, right: np.ndarray, bins: int = BINS) -> np.ndarray:
    """Per confidence bin: (count, sum of confidence, count right), (bins, 3); bins of many
    episodes add up, so the pooled calibration error needs no episode kept."""
    confidence = np.asarray(confidence, dtype=float)
    which = np.minimum((confidence * bins).astype(int), bins - 1)
    out = np.zeros((bins, 3))
    np.add.at(out[:, 0], which, 1.0)
    np.add.at(out[:, 1], which, confidence)
    np.add.at(out[:, 2], which, np.asarray(right, dtype=float))
    return out


def error_of_bins(totals: np.ndarray) -> float:
    """Expected calibration error from summed `calibration_bins`."""
    count = totals[:, 0]
    used = count > 0
    if not used.any():
        return float("nan")
    gap = np.abs(totals[used, 2] - totals[used, 1]) / count[used]
    return float(np.sum(count[used] / count.sum() * gap))


def belief_bins(posterior: np.ndarray, goal: int, bins: int = BINS) -> np.ndarray:
    posterior = _checked(posterior, goal)
    return calibration_bins(posterior.max(axis=1), top_credit(posterior, goal), bins)


def calibration_error(posteriors: list[np.ndarray], goals: list[int], bins: int = BINS) -> float:
    """Expected calibration error of the top goal's probability over many episodes' ticks."""
    totals = sum(
        (belief_bins(p, g, bins) for p, g in zip(posteriors, goals, strict=True)),
        np.zeros((bins, 3)),
    )
    return error_of_bins(totals)


def episode_scores(posterior: np.ndarray, goal: int) -> dict:
    """Every per-episode figure of a belief (T, G) whose true goal is `goal`."""
    posterior = _checked(posterior, goal)
    return {
        "mean_log_p": mean_log_p(posterior, goal),
        "accuracy": float(np.mean(top_credit(posterior, goal))),
        "accuracy_by_seen": accuracy_by_seen(posterior, goal),
        "settled_at": settled_at(posterior, goal),
        "brier": brier(posterior, goal),
    }


def guess_scores(predictive: np.ndarray, answer: int) -> dict:
    """A guess's log-loss under a predicted answer distribution, and whether the most
    probable answer was the one given."""
    predictive = np.asarray(predictive, dtype=float)
    if predictive.ndim != 1 or not 0 <= answer < len(predictive):
        raise ValueError(f"need an answer distribution and an answer in it, got {answer}")
    return {
        "log_loss": float(-np.log(max(predictive[answer], FLOOR))),
        "right": bool(int(np.argmax(predictive)) == answer),
        "confidence": float(predictive.max()),
    }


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


def recommend(
    gains: dict[int, tuple[int, float, float]], current: int | None
) -> tuple[int | None, str]:
    """The version to make current, and why, from each version's (unseen episodes, mean
    gain over the default weights, the gain's interval low) and the current version.

    A version has earned its place when its interval is above zero on at least MIN_EPISODES
    episodes it had not seen. The current version stays if it earned it, or if it is too new
    to judge and newer than every version that earned it (it learned from more). Otherwise the
    newest version that earned it; None when no version has."""
    judged = {v for v, (n, _, _) in gains.items() if n >= MIN_EPISODES}
    earned = sorted(v for v in judged if gains[v][2] > 0.0)
    if current in judged:
        if current in earned:
            return current, f"v{current} is current and beats the default weights"
        if earned:
            return earned[-1], (
                f"v{earned[-1]} is the newest version that beats the default weights; "
                f"the current v{current} does not"
            )
        return None, "no version beats the default weights on the episodes it had not seen"
    if not earned:
        return None, "no version beats the default weights on enough episodes it had not seen"
    if current is not None and current > earned[-1]:
        return current, (
            f"v{current} is current, too new to judge, and learned from more than "
            f"v{earned[-1]}, the newest that beats the default weights"
        )
    return earned[-1], f"v{earned[-1]} is the newest version that beats the default weights"
