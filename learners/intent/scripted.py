"""A prediction made wrong on purpose, for a study's robot-wrong condition (issue 28).

The original study gave people a robot whose prediction was wrong. A person's goal cannot be
changed by the experimenter, so the robot's belief is: for the first part of the motion the
posterior it acts on (arbitration, P, hindsight, the demo's `posterior` column) is the
predictor's with the odds of a chosen wrong goal raised by e^bias,

    p'(g) ∝ p(g) e^{bias [g = wrong]}    while progress < until,    p'(g) = p(g) after,

where progress is how much of the straight-line distance from where the episode began to
the target's nearest pregrasp the hand has covered: 1 - |x - pre| / |x_0 - pre|, in [0, 1]
(the hand may stray back). Once progress first reaches `until` the bias is gone for the rest
of the episode, and the predictor's own belief, which kept counting the user's evidence the
whole time, is the robot's again at once. With the default bias of 4 nats a wrong goal the
predictor gives 0.2 is acted on at 0.93, and one it gives 0.05 at 0.74 (five goals).
"""

from __future__ import annotations

import math

import numpy as np

from learners.base.goals import GoalSet

DEFAULT_UNTIL = 0.6  # the share of the way during which the robot is wrong
DEFAULT_BIAS = 4.0  # nats added to the wrong goal's log-odds


class WrongPrediction:
    """The script of one episode in a scene: the user's target, the goal the robot is made to
    favour, for how much of the way, and how strongly. ValueError for a script that cannot
    be run (a goal not in the scene, the wrong goal the target, a share or bias out of range)."""

    def __init__(
        self,
        goals: GoalSet,
        target: int,
        wrong: int,
        until: float = DEFAULT_UNTIL,
        bias: float = DEFAULT_BIAS,
    ):
        for name, goal in (("target", target), ("wrong", wrong)):
            if not 0 <= goal < len(goals.goals):
                raise ValueError(f"{name} goal {goal} is not one of the {len(goals.goals)} goals")
        if wrong == target:
            raise ValueError("the wrong goal must differ from the target")
        if not 0.0 < until <= 1.0:
            raise ValueError(f"until is a share of the way in (0, 1], got {until}")
        if not (math.isfinite(bias) and bias > 0.0):
            raise ValueError(f"bias must be a positive number of nats, got {bias}")
        self.target, self.wrong, self.until, self.bias = target, wrong, until, bias
        self._pregrasps = np.array([g.pregrasp for g in goals.goals[target].grasps])
        self.reset()

    def reset(self) -> None:
        """A new episode: the way is measured again from where the hand is at the first tick."""
        self._pregrasp: np.ndarray | None = None
        self._start = 0.0
        self._released = False

    def progress(self, position: np.ndarray) -> float:
        """The share of the way to the target's nearest pregrasp covered (0 at the start)."""
        if self._pregrasp is None:
            nearest = int(np.argmin(np.linalg.norm(self._pregrasps - position, axis=1)))
            self._pregrasp = self._pregrasps[nearest]
            self._start = float(np.linalg.norm(self._pregrasp - position))
        left = float(np.linalg.norm(self._pregrasp - position))
        return 1.0 - left / self._start if self._start > 1e-9 else 1.0

    def apply(self, posterior: np.ndarray, position: np.ndarray) -> np.ndarray:
        """The posterior the robot acts on this tick (the predictor's own, once released)."""
        if self._released or self.progress(position) >= self.until:
            self._released = True
            return posterior
        biased = posterior.copy()
        biased[self.wrong] *= math.exp(self.bias)
        return biased / biased.sum()


def script_of(trial: dict | None, goals: GoalSet) -> WrongPrediction | None:
    """The script a study's trial asks for (protocols/messages.py TRIAL: `target`, and
    `wrong` with its `goal`, `until` and `bias`), None for a trial without one or no trial;
    ValueError for a target the scene lacks, or a script that cannot be run."""
    if trial is None:
        return None
    target, wrong = trial["target"], trial.get("wrong")
    if not 0 <= target < len(goals.goals):
        raise ValueError(f"target {target} is not one of the {len(goals.goals)} goals")
    if wrong is None:
        return None
    until, bias = wrong.get("until", DEFAULT_UNTIL), wrong.get("bias", DEFAULT_BIAS)
    return WrongPrediction(goals, target, wrong["goal"], until, bias)
