"""A committee of observer models, weighed by their evidence: the learner need not bet on one
way of reading motion.

Each member is a belief over theta (learners/legibility/observer_belief.py) that reads the
first `width` cues of the bank (learners/legibility/cue_bank.py): "cues" the observer
model's three, "bank" all eight. A member's evidence is the probability it gave the user's
answers before seeing each one (its posterior predictive, answer by answer), so the marginal
likelihood p(answers | member), with equal prior odds. What the committee predicts is the
evidence-weighted mixture (Bayesian model averaging): an observer the three cues describe
lets the small model win on Occam's razor, one they do not hands the weight to the bank.

As a belief for queries (`table`), the committee is one cloud: every member's particles,
each with its member's share of the evidence times its own weight. Information about an
answer under that cloud counts what the members disagree on (which of them is right) as
well as what each is unsure of.
"""

from __future__ import annotations

from collections.abc import Collection, Iterable, Mapping, Sequence

import numpy as np

from learners.legibility.cue_bank import BANK
from learners.legibility.observer import CUES, Theta, answer_table
from learners.legibility.observer_belief import (
    PARTICLES,
    Observation,
    ObserverBelief,
    answer_observations,
    systematic,
    user_seed,
)

MEMBERS = {"cues": len(CUES), "bank": len(BANK)}  # a member's name: the bank's cues it reads
POSTERIOR_SAMPLE = 32  # particles legible motion is made for (`sample`), averaged over


class Committee:
    """Beliefs of several widths over the bank's cues, with their log evidence."""

    def __init__(
        self, beliefs: Mapping[str, ObserverBelief], log_evidence: Sequence[float] | None = None
    ):
        self.beliefs = dict(beliefs)
        self.widths = {n: b.particles.weights.shape[1] for n, b in self.beliefs.items()}
        count = len(self.beliefs)
        self.log_evidence = np.zeros(count) if log_evidence is None else np.array(log_evidence)

    @classmethod
    def from_prior(
        cls, seed: int = 0, members: Mapping[str, int] = MEMBERS, count: int = PARTICLES
    ) -> Committee:
        """Each member from its flat prior, its particles from a seed of its own."""
        return cls(
            {
                name: ObserverBelief.from_prior(seed + k, count=count, cues=width)
                for k, (name, width) in enumerate(members.items())
            }
        )

    @property
    def model_weights(self) -> dict[str, float]:
        """Each member's posterior probability, from its evidence."""
        w = np.exp(self.log_evidence - self.log_evidence.max())
        return dict(zip(self.beliefs, (w / w.sum()).tolist(), strict=True))

    def _read(self, name: str, features: np.ndarray) -> np.ndarray:
        width = self.widths[name]
        features = np.asarray(features, dtype=float)
        if features.shape[-1] < width:
            raise ValueError(
                f"member {name!r} reads {width} cues; the features have {features.shape[-1]}"
            )
        return features[..., :width]

    def update(self, observations: Sequence[Observation]) -> None:
        """Each member's belief takes the answer in, and its evidence grows by the
        probability it gave the answer before (one likelihood per member: `update`'s)."""
        for k, (name, belief) in enumerate(self.beliefs.items()):
            self.log_evidence[k] += belief.update(
                [(self._read(name, f), a) for f, a in observations]
            )

    def predictive(self, features: np.ndarray) -> np.ndarray:
        """P(answer) for stops' features (..., G, C): the members' mixture, (..., G + 1)."""
        shares = self.model_weights
        return sum(
            shares[name] * belief.predictive(self._read(name, features))
            for name, belief in self.beliefs.items()
        )

    def _cloud(self, count: int | None) -> tuple[np.ndarray, dict[str, Theta]]:
        """Every member's particles as one cloud: weights (M,) and each member's particles
        in it. Given `count`, that many drawn by weight (`systematic`), each weighing the
        same."""
        shares = self.model_weights
        cloud = np.concatenate([shares[n] * b.weights for n, b in self.beliefs.items()])
        pick = np.arange(len(cloud)) if count is None else systematic(cloud, count)
        weights = cloud[pick] if count is None else np.full(count, 1.0 / count)
        members, offset = {}, 0
        for name, belief in self.beliefs.items():
            size = len(belief.weights)
            rows = pick[(pick >= offset) & (pick < offset + size)] - offset
            offset += size
            theta = belief.particles
            members[name] = Theta(theta.weights[rows], theta.beta[rows], theta.threshold[rows])
        return weights, members

    def table(
        self, features: np.ndarray, count: int | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """The cloud's weights (M,) and answer probabilities (G + 1, N, M) for stops'
        features (N, G, C) (`_cloud`, `answer_table`)."""
        weights, members = self._cloud(count)
        tables = [answer_table(self._read(name, features), t) for name, t in members.items()]
        return weights, np.concatenate(tables, axis=2)

    def sample(self, count: int) -> Theta:
        """`count` particles of the cloud drawn by weight, each member's weights widened to
        the widest member's cues (the others at 0): a posterior for legible motion to
        average over (learners/legibility/legible.py)."""
        width = max(self.widths.values())
        _, members = self._cloud(count)
        return Theta(
            np.vstack([padded(t.weights, width) for t in members.values()]),
            np.concatenate([t.beta for t in members.values()]),
            np.concatenate([t.threshold for t in members.values()]),
        )

    def spread(self) -> float:
        """The largest posterior standard deviation of a cue weight over the mixture (a
        narrower member's other weights at 0): how unsure the committee still is."""
        width = max(self.widths.values())
        shares = self.model_weights
        first, second = np.zeros(width), np.zeros(width)
        for name, belief in self.beliefs.items():
            w = belief.weights
            cues = self.widths[name]
            first[:cues] += shares[name] * (w @ belief.particles.weights)
            second[:cues] += shares[name] * (w @ belief.particles.weights**2)
        return float(np.sqrt(np.max(np.maximum(second - first**2, 0.0))))

    def mean(self) -> Theta:
        """The mixture's mean over the widest member's cues (a narrower member's others at
        0), beta's geometric mean and the threshold's mean."""
        width = max(self.widths.values())
        shares = self.model_weights
        weights, log_beta, threshold = np.zeros(width), 0.0, 0.0
        for name, belief in self.beliefs.items():
            m = belief.mean()
            weights[: self.widths[name]] += shares[name] * m.weights
            log_beta += shares[name] * float(np.log(m.beta))
            threshold += shares[name] * float(m.threshold)
        return Theta(weights, np.exp(log_beta), threshold)


def padded(features: np.ndarray, width: int = len(BANK)) -> np.ndarray:
    """Features of the first cues alone with the others at 0: a guess stored before the
    bank (the three cues) is no evidence about the others."""
    features = np.asarray(features, dtype=float)
    missing = width - features.shape[-1]
    if missing <= 0:
        return features
    return np.concatenate([features, np.zeros((*features.shape[:-1], missing))], axis=-1)


def replay_guesses(
    user: str,
    guesses: Iterable[Mapping],
    versions: Collection[int],
    start: Committee | None = None,
) -> Committee:
    """The user's committee after their guesses (dicts with model_version, features,
    answer) that `versions` made, in order, from `start` (the prior the lineage began
    from: by default the flat one, learners/legibility/population.py `committee_from`):
    the legibility service's belief and offline evaluation's are rebuilt the same way."""
    committee = Committee.from_prior(user_seed(user)) if start is None else start
    for guess in guesses:
        if guess["model_version"] in versions:
            committee.update(answer_observations(padded(guess["features"]), guess["answer"]))
    return committee
