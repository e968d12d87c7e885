"""Simulated observers: models of people guessing the goal of the robot's motion.

Each observer has hidden parameters theta* and reads a motion as the observer model does
(learners/legibility/observer.py: path, orientation and aperture cues), with three differences from
the model the robot learns, because people are not that model:

    not sure     the observer forms a belief over the goals, softmax(beta w.phi), picks a
                 goal from it (probability matching, as people's choices under uncertainty
                 go), and says "not sure" when the goal picked holds less than their
                 threshold: a relative test, where the model has an absolute logit;
    lapse        a share of answers at random (inattention, slips of the key);
    kind         "model": the model's cues; "l1": path costs measured along the axes (an
                 observer who judges a detour by the city-block distance); "late": hand
                 cues read only after half the reach (an observer who only notices the hand
                 near the objects). The last two the model cannot represent.

Parameters, drawn per observer from the seed:
    cue weights  Dirichlet(1, 1, 1): every mix of cues as likely
    beta         log-uniform on [3, 30]: from hesitant to sharp readers
    threshold    uniform on [0.4, 0.7]
    lapse        uniform on [0, 0.08]
None of these is fitted to a figure: they span what the literature describes (some people
read the hand's aperture, some do not: Kebude et al. 2018; observers differ, Busch et al.
2017) and the benchmark reports them with its results.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from learners.legibility.observer import PATH_SCALE, Layout, Snippet, cue_features, path_lengths

KINDS = ("model", "l1", "late")
BETA_RANGE = (3.0, 30.0)
THRESHOLD_RANGE = (0.4, 0.7)
LAPSE_RANGE = (0.0, 0.08)
LATE_FROM = 0.5  # of the reach: when a "late" observer starts reading the hand's cues


@dataclass(frozen=True)
class SimulatedObserver:
    weights: np.ndarray  # (3,) on the simplex
    beta: float
    threshold: float
    lapse: float
    kind: str = "model"

    def features(self, layout: Layout, snippet: Snippet) -> np.ndarray:
        """The cues as this observer reads them at every sample: (K, G, 3)."""
        phi = cue_features(layout, snippet)
        if self.kind == "l1":
            here = snippet.positions[:, None, :]
            start = np.abs(layout.goals - layout.start).sum(axis=1)
            travelled = path_lengths(snippet.positions)  # along the path, as drawn
            phi[..., 0] = (
                start[None] - np.abs(layout.goals[None] - here).sum(axis=2) - travelled[:, None]
            ) / PATH_SCALE
        elif self.kind == "late":
            reach = np.linalg.norm(snippet.positions - layout.start, axis=1)
            total = np.linalg.norm(layout.goals - layout.start, axis=1).min()
            phi[..., 1:] *= (reach / total >= LATE_FROM)[:, None, None]
        return phi

    def answer_distribution(self, features: np.ndarray) -> np.ndarray:
        """P(answer) from one stop's cues (G, 3): (G + 1,), the last "not sure"."""
        logits = self.beta * features @ self.weights
        belief = np.exp(logits - logits.max())
        belief /= belief.sum()
        sure = belief >= self.threshold
        p = np.append(belief * sure, np.sum(belief * ~sure))
        return (1.0 - self.lapse) * p + self.lapse / len(p)

    def answer(self, features: np.ndarray, rng: np.random.Generator) -> int:
        p = self.answer_distribution(features)
        return int(rng.choice(len(p), p=p))

    def distributions(self, layout: Layout, snippet: Snippet) -> np.ndarray:
        """(K, G + 1): P(answer) had the motion stopped at each sample (as the observers
        outside the family give it: sim/outside_observers.py)."""
        return np.array([self.answer_distribution(f) for f in self.features(layout, snippet)])

    def answer_at(self, layout: Layout, snippet: Snippet, stop: int, rng) -> int:
        return self.answer(self.features(layout, snippet)[stop], rng)

    def describe(self) -> dict:
        return {
            "kind": self.kind,
            "weights": [round(float(w), 4) for w in self.weights],
            "beta": round(self.beta, 3),
            "threshold": round(self.threshold, 3),
            "lapse": round(self.lapse, 4),
        }


def draw_observers(count: int, seed: int, kind: str = "model") -> list[SimulatedObserver]:
    if kind not in KINDS:
        raise ValueError(f"unknown observer kind {kind!r}; choose one of {KINDS}")
    rng = np.random.default_rng([seed, KINDS.index(kind)])
    return [
        SimulatedObserver(
            rng.dirichlet(np.ones(3)),
            float(np.exp(rng.uniform(*np.log(BETA_RANGE)))),
            float(rng.uniform(*THRESHOLD_RANGE)),
            float(rng.uniform(*LAPSE_RANGE)),
            kind,
        )
        for _ in range(count)
    ]
