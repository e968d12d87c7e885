"""Observers outside the model's family: ways of reading motion from the literature that the
robot's observer model (learners/legibility/observer.py) does not contain. They test the
legibility learner and are never used to fit it (docs/simulated-users.md lists them with
their parameters and sources).

Each family scores every goal at every sample of a motion (`evidence`, in units of about
one between neighbouring goals at mid-reach, as the model's cues are), from what it reads:

    inverse_planning  Bayesian inverse planning with changing goals (Baker, Saxe & Tenenbaum,
                      Cognition 2009): each step of the hand is evidence for the goals it
                      brings nearer, as for a noisily rational agent, old steps forgotten at
                      the rate a goal may change (`memory`, s), and the latest velocity
                      extrapolated `horizon` s ahead.
    heading           the direction of the hand's recent velocity (over `window` s): the
                      angle between it and each goal, in units of HEADING_SCALE.
    time_to_contact   the goal the hand would reach first at its recent velocity: distance
                      over closing speed (Lee's tau, 1976), in units of TTC_SCALE; a goal
                      the hand does not close on gets TTC_CAP.
    pointing          where the tilted gripper points: the distance of each goal from the
                      ray along the approach axis, read only once the gripper tilts (fully
                      from POINT_FULL_TILT): the gripper read as a pointer (Sauppé &
                      Mutlu, HRI 2014, on robots' pointing).
    grasp_fit         the object the closing gripper would just fit: among the objects no
                      wider than the opening, the one with the least slack; wider ones do
                      not fit at all (a one-sided reading, where the model's is symmetric).
    nearness          the hand's pull toward the nearest object: the distance to each.
    mixture           two or three of these, each with its own weight (Dirichlet(1, ...)).

The answer, with the observer's own parameters: a belief softmax(beta * evidence); a goal
picked from it (probability matching), and "not sure" by the observer's own rule:
`threshold` (the goal picked holds less than tau of the belief, as sim/observers.py) or
`margin` (the two likeliest goals are within m of each other, smoothly over MARGIN_WIDTH);
and a lapse, answers at random. The families and ranges are set from the sources' own
descriptions, never tuned to a figure of the learner's.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from learners.legibility.observer import DOWN, OPEN, PATH_SCALE, Layout, Snippet

FAMILIES = (
    "inverse_planning",
    "heading",
    "time_to_contact",
    "pointing",
    "grasp_fit",
    "nearness",
    "mixture",
)
READERS = FAMILIES[:-1]  # the ones a mixture mixes
RULES = ("threshold", "margin")

HEADING_SCALE = np.radians(10.0)  # rad between a goal's direction and the heading
MIN_SPEED = 0.01  # m/s: slower, the hand has no heading (and no time to contact)
TTC_SCALE = 0.5  # s
TTC_CAP = 10.0  # units: a goal the hand does not close on
POINT_SCALE = 0.05  # m off the pointing ray
POINT_MIN_TILT = np.radians(5.0)  # below it the gripper points nowhere
POINT_FULL_TILT = np.radians(25.0)
FIT_SCALE = 0.01  # m of slack
FIT_CLOSED = 0.015  # m from open: the gripper is read once closed this far (fully)
FIT_WIDER = 5.0  # units: an object wider than the opening
NEAR_SCALE = 0.05  # m
MARGIN_WIDTH = 0.03  # of belief: the margin rule's smoothness

BETA_RANGE = (1.0, 10.0)  # log-uniform
THRESHOLD_RANGE = (0.4, 0.7)
MARGIN_RANGE = (0.1, 0.4)
LAPSE_RANGE = (0.0, 0.08)
MEMORY_RANGE = (0.3, 3.0)  # s, log-uniform
HORIZON_RANGE = (0.0, 0.4)  # s
WINDOW_RANGE = (0.1, 0.4)  # s


def _velocity(snippet: Snippet, window: float) -> np.ndarray:
    """The hand's mean velocity over the last `window` s at every sample: (K, 3)."""
    times, positions = snippet.times, snippet.positions
    earlier = np.searchsorted(times, times - window, side="left")
    span = np.maximum(times - times[earlier], 1e-9)
    velocity = (positions - positions[earlier]) / span[:, None]
    velocity[times - times[earlier] <= 0] = 0.0
    return velocity


def _distances(layout: Layout, points: np.ndarray) -> np.ndarray:
    """(K, G): from each point to each goal."""
    return np.linalg.norm(layout.goals[None] - points[:, None], axis=2)


def inverse_planning(
    layout: Layout, snippet: Snippet, memory: float, horizon: float, window: float
) -> np.ndarray:
    here = _distances(layout, snippet.positions)
    progress = np.vstack([np.zeros((1, here.shape[1])), here[:-1] - here[1:]]) / PATH_SCALE
    decay = np.exp(-np.diff(snippet.times, prepend=snippet.times[0]) / memory)
    score = np.zeros_like(here)
    running = np.zeros(here.shape[1])
    for k in range(len(here)):
        running = running * decay[k] + progress[k]
        score[k] = running
    ahead = snippet.positions + horizon * _velocity(snippet, window)
    return score + (here - _distances(layout, ahead)) / PATH_SCALE


def heading(layout: Layout, snippet: Snippet, window: float) -> np.ndarray:
    velocity = _velocity(snippet, window)
    to_goal = layout.goals[None] - snippet.positions[:, None]
    speed = np.linalg.norm(velocity, axis=1)
    cos = np.einsum("kgi,ki->kg", to_goal, velocity) / np.maximum(
        np.linalg.norm(to_goal, axis=2) * speed[:, None], 1e-12
    )
    angle = np.arccos(np.clip(cos, -1.0, 1.0))
    return np.where(speed[:, None] >= MIN_SPEED, -angle / HEADING_SCALE, 0.0)


def time_to_contact(layout: Layout, snippet: Snippet, window: float) -> np.ndarray:
    velocity = _velocity(snippet, window)
    to_goal = layout.goals[None] - snippet.positions[:, None]
    distance = np.linalg.norm(to_goal, axis=2)
    closing = np.einsum("kgi,ki->kg", to_goal, velocity) / np.maximum(distance, 1e-12)
    tau = np.where(closing >= MIN_SPEED, distance / np.maximum(closing, 1e-12), np.inf)
    moving = np.linalg.norm(velocity, axis=1)[:, None] >= MIN_SPEED
    return np.where(moving, -np.minimum(tau / TTC_SCALE, TTC_CAP), 0.0)


def pointing(layout: Layout, snippet: Snippet) -> np.ndarray:
    axis = snippet.approach / np.linalg.norm(snippet.approach, axis=1, keepdims=True)
    tilt = np.arccos(np.clip(axis @ DOWN, -1.0, 1.0))
    to_goal = layout.goals[None] - snippet.positions[:, None]
    along = np.einsum("kgi,ki->kg", to_goal, axis)
    off = np.linalg.norm(to_goal - np.maximum(along, 0.0)[..., None] * axis[:, None], axis=2)
    read = np.clip((tilt - POINT_MIN_TILT) / (POINT_FULL_TILT - POINT_MIN_TILT), 0.0, 1.0)
    return -read[:, None] * off / POINT_SCALE


def grasp_fit(layout: Layout, snippet: Snippet) -> np.ndarray:
    opening = snippet.aperture[:, None]
    slack = opening - layout.widths[None]
    misfit = np.where(slack >= 0.0, slack / FIT_SCALE, FIT_WIDER - slack / FIT_SCALE)
    closed = np.clip((OPEN - snippet.aperture) / FIT_CLOSED, 0.0, 1.0)[:, None]
    return -closed * misfit


def nearness(layout: Layout, snippet: Snippet) -> np.ndarray:
    return -_distances(layout, snippet.positions) / NEAR_SCALE


@dataclass(frozen=True)
class OutsideObserver:
    """One observer of a family, with its own reading parameters and answer rule."""

    family: str
    beta: float
    rule: str  # "threshold" or "margin"
    level: float  # tau of the threshold rule, m of the margin rule
    lapse: float
    mix: dict[str, float] = field(default_factory=dict)  # reader -> weight (one, or a mixture)
    memory: float = 1.0  # s: inverse planning's forgetting
    horizon: float = 0.2  # s: inverse planning's extrapolation
    window: float = 0.2  # s: the span of the velocity read (extrapolated, headed, closing)

    def evidence(self, layout: Layout, snippet: Snippet) -> np.ndarray:
        """(K, G): every goal's evidence at every sample, as this observer reads it."""
        readers = {
            "inverse_planning": lambda: inverse_planning(
                layout, snippet, self.memory, self.horizon, self.window
            ),
            "heading": lambda: heading(layout, snippet, self.window),
            "time_to_contact": lambda: time_to_contact(layout, snippet, self.window),
            "pointing": lambda: pointing(layout, snippet),
            "grasp_fit": lambda: grasp_fit(layout, snippet),
            "nearness": lambda: nearness(layout, snippet),
        }
        return sum(weight * readers[name]() for name, weight in self.mix.items())

    def distributions(self, layout: Layout, snippet: Snippet) -> np.ndarray:
        """(K, G + 1): P(answer) had the motion stopped at each sample; the last "not sure"."""
        logits = self.beta * self.evidence(layout, snippet)
        belief = np.exp(logits - logits.max(axis=1, keepdims=True))
        belief /= belief.sum(axis=1, keepdims=True)
        if self.rule == "threshold":
            unsure = (belief < self.level).astype(float)  # per goal picked
        else:
            top = np.sort(belief, axis=1)
            margin = top[:, -1] - (top[:, -2] if belief.shape[1] > 1 else 0.0)
            unsure = np.repeat(
                1.0 / (1.0 + np.exp((margin - self.level) / MARGIN_WIDTH))[:, None],
                belief.shape[1],
                axis=1,
            )
        p = np.concatenate(
            [belief * (1.0 - unsure), np.sum(belief * unsure, axis=1, keepdims=True)], axis=1
        )
        return (1.0 - self.lapse) * p + self.lapse / p.shape[1]

    def answer_at(self, layout: Layout, snippet: Snippet, stop: int, rng) -> int:
        p = self.distributions(layout, snippet)[stop]
        return int(rng.choice(len(p), p=p))

    def describe(self) -> dict:
        out = {
            "family": self.family,
            "mix": {k: round(v, 4) for k, v in self.mix.items()},
            "beta": round(self.beta, 3),
            "rule": self.rule,
            "level": round(self.level, 3),
            "lapse": round(self.lapse, 4),
        }
        if "inverse_planning" in self.mix:
            out |= {"memory": round(self.memory, 3), "horizon": round(self.horizon, 3)}
        if {"inverse_planning", "heading", "time_to_contact"} & self.mix.keys():
            out["window"] = round(self.window, 3)
        return out


def draw_outside(count: int, seed: int, family: str) -> list[OutsideObserver]:
    """`count` observers of a family, their parameters drawn from the seed (the ranges above)."""
    if family not in FAMILIES:
        raise ValueError(f"unknown observer family {family!r}; choose one of {FAMILIES}")
    rng = np.random.default_rng([seed, 1000 + FAMILIES.index(family)])
    out = []
    for _ in range(count):
        if family == "mixture":
            names = rng.choice(READERS, size=int(rng.integers(2, 4)), replace=False)
            weights = rng.dirichlet(np.ones(len(names)))
            mix = {str(name): float(w) for name, w in zip(names, weights, strict=True)}
        else:
            mix = {family: 1.0}
        rule = RULES[int(rng.integers(len(RULES)))]
        out.append(
            OutsideObserver(
                family=family,
                beta=float(np.exp(rng.uniform(*np.log(BETA_RANGE)))),
                rule=rule,
                level=float(
                    rng.uniform(*(THRESHOLD_RANGE if rule == "threshold" else MARGIN_RANGE))
                ),
                lapse=float(rng.uniform(*LAPSE_RANGE)),
                mix=mix,
                memory=float(np.exp(rng.uniform(*np.log(MEMORY_RANGE)))),
                horizon=float(rng.uniform(*HORIZON_RANGE)),
                window=float(rng.uniform(*WINDOW_RANGE)),
            )
        )
    return out
