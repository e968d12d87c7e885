"""Simulated users who learn: teleoperators whose habits change with experience, with the
robot's feedback or without it.

A learning user starts with a habit that makes their intent hard to read: one axis at a time
(`axis`), or a detour to one side (`detour`). Their *style* s in [0, 1] is how much of it is
left: the route's corners are pulled toward the straight line by (1 - s) (axis), or the
detour is s times its first size (detour); s = 0 is the direct reach. Their adaptability a in
[0, 1] scales every change: 0 is a stubborn user, who never changes (the control), 1 a quick
one. With practice alone, in both arms alike, hesitation and noise shrink a little each
episode (by a x 5% and a x 3%: the power law of practice, Newell & Rosenbloom 1981, early
episodes). What the style does next depends on what the user is told:

- **With feedback** (learners/coaching.py: what misled the robot, and a tip): after an
  episode whose tip is not `clear`, the user straightens their route by a x FEEDBACK_STEP (a
  direction: the attribution says which leg of the motion fitted another object). People
  misread advice: with probability MISREAD they change it the wrong way. A `clear` episode
  changes nothing (they keep what worked).
- **Without feedback**, only the outcome: how long the episode took for how far the object
  was (seconds per metre of the straight way to it: people know a far object takes longer),
  perceived with log-normal noise (sigma PERCEIVED_NOISE). Trial and error with an
  aspiration level (Karandikar et al. 1998, J. Econ. Theory 80: satisficing with evolving
  aspirations): each episode tries a style a x TRIAL_STEP away (toward the feasible side,
  else either way), kept if it felt better than the aspiration; the aspiration moves toward
  every outcome felt (weight ASPIRATION_RATE), so one lucky episode does not block learning.

Why it is a fair model of people, not a device for a figure: feedback about *how* a movement
went (knowledge of performance) speeds motor learning over feedback about its outcome alone
(knowledge of results; Salmoni, Schmidt & Walter 1984, Psychol. Bull. 95), and outcome-only
learning is trial and error under noise; people differ in how much they adapt, and some do
not (Nikolaidis et al., HRI 2017: bounded-memory adaptation, stubborn users); advice is
followed imperfectly (MISREAD). The steps are not tuned to the benchmark: FEEDBACK_STEP and
TRIAL_STEP are the same size, so the arms differ only in what the user learns from.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from dataclasses import dataclass

import numpy as np

from learners.scene import Scene
from sim.users import SimulatedUser, UserParams, sample_user

STARTS = ("axis", "detour")
FEEDBACK_STEP = 0.25
TRIAL_STEP = 0.25
MISREAD = 0.2
PERCEIVED_NOISE = 0.15
ASPIRATION_RATE = 0.3
PRACTICE_HESITATION = 0.05
PRACTICE_NOISE = 0.03


def straightened(route: list[np.ndarray], start: np.ndarray, style: float) -> list[np.ndarray]:
    """A route's corners pulled toward the straight line from `start` to its end (the
    pregrasp), each to the point at the same fraction of the way: style 1 keeps the route,
    0 is the straight line."""
    points = [start, *route]
    legs = [float(np.linalg.norm(b - a)) for a, b in itertools.pairwise(points)]
    total = sum(legs) or 1.0
    end = route[-1]
    out, walked = [], 0.0
    for corner, leg in zip(route[:-1], legs, strict=False):
        walked += leg
        on_line = start + (walked / total) * (end - start)
        out.append(on_line + style * (corner - on_line))
    return [*out, end]


class StyledUser(SimulatedUser):
    """One episode of a learning user: their route with the style they have now."""

    def __init__(self, params: UserParams, style: float, *args, **kwargs):
        if params.strategy == "around":  # a detour: its size is the style
            params = dataclasses.replace(params, detour=style * params.detour)
        super().__init__(params, *args, **kwargs)
        self.style = style

    def _head_for(self, goal: int, position: np.ndarray, orientation: np.ndarray) -> None:
        super()._head_for(goal, position, orientation)
        if self.params.strategy == "axis":
            self.route = straightened(self.route, position, self.style)


@dataclass
class LearningUser:
    """A person across episodes (module docstring): their habit, how adaptable they are,
    and the style they have reached."""

    params: UserParams  # the habit at the start (strategy axis, or around for a detour)
    start: str
    adaptability: float
    rng: np.random.Generator
    style: float = 1.0
    episodes: int = 0
    trying: float = 1.0  # the style of the episode being played
    aspiration: float | None = None  # s/m: how long an episode should feel, for the outcome

    def episode(self, scene: Scene, goal: int, noise_seed: int, dt: float, trial: bool):
        """The user for the next episode; `trial` (no feedback): try a style nearby."""
        self.trying = self.style
        if trial and self.aspiration is not None and self.adaptability > 0:
            step = self.adaptability * TRIAL_STEP
            up, down = self.style + step <= 1.0, self.style - step >= 0.0
            sign = 1.0 if (up and not down) else -1.0 if (down and not up) else None
            if sign is None:
                sign = float(self.rng.choice([-1.0, 1.0]))
            self.trying = float(np.clip(self.style + sign * step, 0.0, 1.0))
        practice = self.episodes * self.adaptability
        params = dataclasses.replace(
            self.params,
            hesitation_rate=self.params.hesitation_rate * (1 - PRACTICE_HESITATION) ** practice,
            noise=self.params.noise * (1 - PRACTICE_NOISE) ** practice,
        )
        rng = np.random.default_rng(noise_seed)
        return StyledUser(params, self.trying, scene, goal, rng, dt)

    def learn_from_feedback(self, report: dict) -> None:
        """After an episode, from the robot's feedback (an assist.feedback/1 body)."""
        self.episodes += 1
        if report["tip_kind"] == "clear" or self.adaptability == 0:
            return
        step = self.adaptability * FEEDBACK_STEP
        if self.rng.random() < MISREAD:
            step = -step
        self.style = float(np.clip(self.style - step, 0.0, 1.0))

    def learn_from_outcome(self, time_s: float, distance_m: float) -> None:
        """After an episode, from how long it felt for the way to the object (trial and
        error against an aspiration)."""
        self.episodes += 1
        noise = math.exp(PERCEIVED_NOISE * float(self.rng.standard_normal()))
        felt = time_s / max(distance_m, 0.05) * noise
        if self.aspiration is None:
            self.aspiration = felt
            return
        if self.trying != self.style and felt < self.aspiration:
            self.style = self.trying
        self.aspiration += ASPIRATION_RATE * (felt - self.aspiration)


def sample_learning_user(start: str, adaptability: float, rng: np.random.Generator) -> LearningUser:
    """A learning user with the habit `start` (axis or detour) and individual hands."""
    if start not in STARTS:
        raise ValueError(f"unknown start {start!r}; choose one of {', '.join(STARTS)}")
    if not 0.0 <= adaptability <= 1.0:
        raise ValueError(f"adaptability must be in [0, 1], got {adaptability}")
    params = sample_user("axis" if start == "axis" else "around", rng)
    return LearningUser(params, start, adaptability, rng)
