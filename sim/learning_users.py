"""Simulated users who learn: teleoperators whose habits change with experience, from what
they perceive of each episode: its outcome, and the robot's feedback when there is one.

A learning user starts with a habit that makes their intent hard to read: one axis at a time
(`axis`), or a detour to one side (`detour`). Their *style* has one aspect per axis, s_x, s_y,
s_z in [0, 1]: how much of their motion along that axis is still done on its own rather than
spread along the way. Each corner of the habit's route is offset from the point of the
straight line at the same fraction of the way; s_k keeps that offset's component along k
(an axis user who spreads y moves along y while moving along x; a detour user who spreads y
strays less sideways in y). No obstacle is looked for: the training bench's scenes have
none. All aspects 0 is the direct reach, all 1 the habit (`habit_left`: the mean of the
aspects the habit strays along). Their adaptability a in [0, 1] scales every change: 0 is a
stubborn user (the control, who runs the same rule with steps of size 0), 1 a quick one. With
practice, in every arm alike, hesitation and noise shrink a little each episode (by a x 5% and
a x 3%: the power law of practice, Newell & Rosenbloom 1981, early episodes).

One rule in every arm, trial and error directed by what the user perceives:

- **Judge the change tried.** After an episode the user feels how it went: how long it took
  for how far the object was (seconds per metre of the straight way to it: people know a far
  object takes longer), with log-normal noise (sigma PERCEIVED_NOISE). A change tried in it
  is kept if it felt better than the aspiration, else dropped; the aspiration moves toward
  every outcome felt (weight ASPIRATION_RATE), so one lucky episode does not block learning
  (Karandikar et al. 1998, J. Econ. Theory 80: satisficing with evolving aspirations).
- **Choose the next change**, a x STEP on one aspect, tried in the next episode. What the user
  perceives picks the aspect and the way:
  - *a report* (learners/training/coaching.py): its tip not `clear`, the aspect its attribution
    names (`motion`: the motion that fitted another object), toward the straight line (every tip
    says so: "on a diagonal", "turn near the object"). A `clear` tip, or a report naming no
    motion, changes nothing (they keep what worked); one naming the turn neither, as these users
    turn the hand only once at the object, where the tip says to. A report with the wrong
    content moves the wrong aspect, or none.
  - *no report*: nothing says what to change, nor which way: an aspect at random, either way
    at random (a step past 0 or 1 stops there).
  People misread advice: with probability MISREAD the change goes the other way.

Parameters (the rest of the person, speed, noise, hesitation, reactions to assistance, is
sim/users.py's, drawn the same way):

    adaptability a    in [0, 1], set by the caller (the bench: uniform on [0.25, 1], stubborn 0)
    STEP              0.25   a change is a x 0.25 of one aspect, in every arm
    MISREAD           0.2    the chance a change goes the other way
    PERCEIVED_NOISE   0.15   sigma of the log-normal noise on how an episode felt (s/m)
    ASPIRATION_RATE   0.3    how far the aspiration moves toward each outcome felt
    PRACTICE_*        0.05, 0.03   hesitation and noise x (1 - that)^(a n) after n episodes

Why it is a fair model of people, not a device for a figure: feedback about *how* a movement
went (knowledge of performance) speeds motor learning over feedback about its outcome alone
(knowledge of results; Salmoni, Schmidt & Walter 1984, Psychol. Bull. 95), and outcome-only
learning is trial and error under noise; people differ in how much they adapt, and some do
not (Nikolaidis et al., HRI 2017: bounded-memory adaptation, stubborn users); advice is
followed imperfectly (MISREAD) and kept only if it seems to pay. The step, the noise and the
judge are the same whatever the user perceives, so arms that differ only in what they are
shown differ only in what the user learns from. The parameters were set before the benchmark
was run and are not fitted to its figures.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from dataclasses import dataclass, field

import numpy as np

from learners.base.scene import Scene
from sim.users import SimulatedUser, UserParams, sample_user

STARTS = ("axis", "detour")
AXES = ("x", "y", "z")  # the aspects of a style: the motion along each axis
STEP = 0.25
MISREAD = 0.2
PERCEIVED_NOISE = 0.15
ASPIRATION_RATE = 0.3
PRACTICE_HESITATION = 0.05
PRACTICE_NOISE = 0.03
STRAIGHTER = -1.0  # the way every tip points: less of the habit
# the aspects along which a start's habit strays from the straight line: an axis user's corners
# lead or lag along every axis, a detour is sideways (horizontal)
HABIT_AXES = {"axis": AXES, "detour": ("x", "y")}

Style = dict[str, float]


def habit(level: float = 1.0) -> Style:
    """A style with every aspect at `level` (1: the habit as it is, 0: the direct reach)."""
    return dict.fromkeys(AXES, level)


def styled_route(route: list[np.ndarray], start: np.ndarray, style: Style) -> list[np.ndarray]:
    """A habit's route (to its end, the pregrasp) with `style` (module docstring): each corner
    moved toward the point of the straight line from `start` at the same fraction of the way,
    axis by axis: the offset along k kept s_k times."""
    points = [start, *route]
    legs = [float(np.linalg.norm(b - a)) for a, b in itertools.pairwise(points)]
    total = sum(legs) or 1.0
    end = route[-1]
    keep = np.array([style[k] for k in AXES])
    out, walked = [], 0.0
    for corner, leg in zip(route[:-1], legs, strict=False):
        walked += leg
        on_line = start + (walked / total) * (end - start)
        out.append(on_line + keep * (corner - on_line))
    return [*out, end]


class StyledUser(SimulatedUser):
    """One episode of a learning user: their habit's route with the style they play."""

    def __init__(self, params: UserParams, style: Style, *args, **kwargs):
        super().__init__(params, *args, **kwargs)
        self.style = style

    def _head_for(self, goal: int, position: np.ndarray, orientation: np.ndarray) -> None:
        super()._head_for(goal, position, orientation)
        self.route = styled_route(self.route, position, self.style)


@dataclass
class LearningUser:
    """A person across episodes (module docstring): their habit, how adaptable they are,
    the style they have reached and the change they are trying."""

    params: UserParams  # the habit at the start (strategy axis, or around for a detour)
    start: str
    adaptability: float
    rng: np.random.Generator
    style: Style = field(default_factory=habit)
    episodes: int = 0
    trial: tuple[str, float] | None = None  # the aspect being tried and its value
    trials: int = 0  # changes chosen so far (of size 0 for a stubborn user)
    aspiration: float | None = None  # s/m: how long an episode should feel

    @property
    def habit_left(self) -> float:
        """How much of the habit is left: the mean of the aspects it strays along."""
        return float(np.mean([self.style[k] for k in HABIT_AXES[self.start]]))

    def playing(self) -> Style:
        """The style of the next episode: the one reached, with the change on trial."""
        if self.trial is None:
            return dict(self.style)
        aspect, value = self.trial
        return {**self.style, aspect: value}

    def episode(
        self, scene: Scene, goal: int, noise_seed: int, dt: float, on_trial: bool = True
    ) -> StyledUser:
        """The user for the next episode; `on_trial` False (a test, not practice) plays the
        style reached, without the change on trial."""
        practice = self.episodes * self.adaptability
        params = dataclasses.replace(
            self.params,
            hesitation_rate=self.params.hesitation_rate * (1 - PRACTICE_HESITATION) ** practice,
            noise=self.params.noise * (1 - PRACTICE_NOISE) ** practice,
        )
        rng = np.random.default_rng(noise_seed)
        style = self.playing() if on_trial else dict(self.style)
        return StyledUser(params, style, scene, goal, rng, dt)

    def learn(self, time_s: float, distance_m: float, report: dict | None) -> None:
        """After an episode (module docstring): judge the change tried in it by how it felt
        (`time_s` for `distance_m` of straight way), then choose the next from `report` (an
        assist.feedback/1 body as the user saw it; None: they saw none)."""
        self.episodes += 1
        felt = time_s / max(distance_m, 0.05)
        felt *= math.exp(PERCEIVED_NOISE * float(self.rng.standard_normal()))
        if self.trial is not None and self.aspiration is not None and felt < self.aspiration:
            aspect, value = self.trial
            self.style[aspect] = value
        if self.aspiration is None:
            self.aspiration = felt
        else:
            self.aspiration += ASPIRATION_RATE * (felt - self.aspiration)
        self.trial = self._next_change(report)
        self.trials += self.trial is not None

    def _next_change(self, report: dict | None) -> tuple[str, float] | None:
        if report is None:
            aspect = AXES[int(self.rng.integers(len(AXES)))]
            way = float(self.rng.choice([-1.0, 1.0]))
        else:
            named = report["attribution"]["motion"] if report["attribution"] else None
            if report["tip_kind"] == "clear" or named not in AXES:
                return None
            aspect, way = named, STRAIGHTER
        if self.rng.random() < MISREAD:
            way = -way
        value = self.style[aspect] + way * self.adaptability * STEP
        return aspect, float(np.clip(value, 0.0, 1.0))


def sample_learning_user(start: str, adaptability: float, rng: np.random.Generator) -> LearningUser:
    """A learning user with the habit `start` (axis or detour) and individual hands."""
    if start not in STARTS:
        raise ValueError(f"unknown start {start!r}; choose one of {', '.join(STARTS)}")
    if not 0.0 <= adaptability <= 1.0:
        raise ValueError(f"adaptability must be in [0, 1], got {adaptability}")
    params = sample_user("axis" if start == "axis" else "around", rng)
    return LearningUser(params, start, adaptability, rng)
