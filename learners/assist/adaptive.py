"""Arbitrating while the robot learns: how aggressive to be with this user on this task, from
a prior on the task's difficulty and the predictor's track record with the user (the
abstract's open question: "a prior on task difficulty, a measure of how good previous
predictions have been").

Difficulty (0 easy .. 1 hard) from the scene alone, the mean of three parts, each in [0, 1]:

    crowding     how close the goals are to each other against how far they are from the
                 start: the mean over goals of clip((SPREAD - nearest other goal) / SPREAD)
                 scaled by how far the goal is (a close pair far away is the hardest to
                 tell apart from the start)
    blocked      the fraction of goals the straight way from the start to runs into an
                 obstacle (grown by 5 cm): a person must go round, and their first motion
                 says little about the goal
    constrained  how far the hand must turn from how it starts to the goal's least turned
                 grasp, against TURN, the mean over goals (turning is slow and fiddly on a
                 joystick that moves or turns: where the robot helps most)

The track record: exponentially weighted means (rate RECORD_RATE) over the user's episodes
that ended at a goal, under the predictor that assisted: `right` (the fraction of ticks the
predicted goal was the true one), `settled_at` (t_c) and `confidently_wrong` (the fraction of
ticks a wrong goal was on top with P >= 0.7), starting from a neutral prior worth PRIOR_WEIGHT
episodes, so one episode does not swing it.

Trust in the predictor = right x (1 - settled_at / 2) x (1 - min(1, confidently_wrong /
WRONG_SCALE)), in [0, 1]. Aggressiveness

    a = A_MAX x clip(trust / FULL_TRUST, 0, 1) x (EASE + (1 - EASE) x difficulty)

grows with the record and with the difficulty, and falls where tasks are easy or predictions
have been wrong (monotone in each: tested). It picks a member of the arbitration family on
the line through timid (a = 0) and aggressive (a = 1), which goes on past aggressive up to
a = A_MAX, alpha_max capped at ALPHA_CAP so the user can always push back. So adaptive is not
bounded by the fixed modes: its members run from timid (ramp 0.6 -> 1.0, alpha_max 0.4) to
ramp 0.15 -> 0.55, alpha_max 0.95 (the cap, reached from a = 1.1), bolder than aggressive
(0.3 -> 0.7, 0.9) at every confidence; a full record on the easiest task already earns
a = A_MAX x EASE = 1.125, past aggressive, and the neutral prior earns a = 0.72 to 0.96 (easy
to hard). Within the episode the member chosen yields (learners/assist/arbitration.py,
`Arbitration.yielded`, the rule `aggressive:yield` and any other `:yield` member follows):
while the user's input points against P, alpha shrinks with the angle between them, to 0 for
an input straight against P. The record and the scene are known before the episode; whether
this episode started with the robot sure of the wrong goal shows only in it, as the user
pushing back.

The constants were set on a calibration run (`assist bench arbitration --users 8 --seed 1`),
not on the seed the benchmark reports: there, with simulated users whose own speed is below
P's, more assistance was faster in every cell, wrong starts included, and the fixed modes'
difference was the demos aggressive assistance spoils for learning. The yield has no
constant of its own to tune (90 degrees is where the user's input stops helping P's; 1 cm/s,
twice the speed the predictor counts as idle, is not a push); it was added after
the reported run had shown the record alone could not tell a wrong start, and checked on the
calibration seed before that run was made again.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from learners.assist.arbitration import ARBITRATION_MODES, Arbitration
from learners.base.geometry import quat_angle
from learners.base.scene import Scene
from learners.intent.routes import segments_hit

SPREAD = 0.30  # m: goals this far apart or more are not crowded
REACH = 0.5  # m: the distance from the start at which crowding counts fully
BLOCK_CLEARANCE = 0.05
TURN = math.radians(90.0)
RECORD_RATE = 0.3
PRIOR_WEIGHT = 3.0
PRIOR = {"right": 0.6, "settled_at": 0.4, "confidently_wrong": 0.1}
WRONG_SCALE = 0.3
A_MAX = 1.5
FULL_TRUST = 0.5  # a record this good or better earns the most aggressive member
EASE = 0.75  # what the easiest task keeps of it
ALPHA_CAP = 0.95
YIELDS = True  # within the episode, give way while the user pushes against P


@dataclass(frozen=True)
class Difficulty:
    crowding: float
    blocked: float
    constrained: float

    @property
    def value(self) -> float:
        return (self.crowding + self.blocked + self.constrained) / 3.0


def task_difficulty(scene: Scene) -> Difficulty:
    """The scene's difficulty prior (module docstring)."""
    goals = scene.goal_set()
    start = scene.start_position
    # each goal's grasp nearest the start stands for it
    points = np.array(
        [
            min((g.position for g in goal.grasps), key=lambda p: np.linalg.norm(p - start))
            for goal in goals.goals
        ]
    )
    crowding = 0.0
    if len(points) > 1:
        gaps = np.linalg.norm(points[:, None] - points[None], axis=2)
        np.fill_diagonal(gaps, np.inf)
        nearest = gaps.min(axis=1)
        far = np.clip(np.linalg.norm(points - start, axis=1) / REACH, 0.0, 1.0)
        crowding = float(np.mean(np.clip((SPREAD - nearest) / SPREAD, 0.0, 1.0) * far))
    blocked = float(
        np.mean(
            [
                any(bool(segments_hit(start, p, box, BLOCK_CLEARANCE)) for box in scene.obstacles)
                for p in points
            ]
        )
    )
    turns = [
        min(quat_angle(scene.start_orientation, g.orientation) for g in goal.grasps)
        for goal in goals.goals
    ]
    constrained = float(np.mean(np.clip(np.array(turns) / TURN, 0.0, 1.0)))
    return Difficulty(crowding, blocked, constrained)


@dataclass(frozen=True)
class TrackRecord:
    """How the predictor has done for a user (module docstring)."""

    episodes: int = 0
    right: float = PRIOR["right"]
    settled_at: float = PRIOR["settled_at"]
    confidently_wrong: float = PRIOR["confidently_wrong"]

    def updated(self, right: float, settled_at: float, confidently_wrong: float) -> TrackRecord:
        """The record after one more episode's scores."""
        for name, value in (
            ("right", right),
            ("settled_at", settled_at),
            ("confidently_wrong", confidently_wrong),
        ):
            if not (math.isfinite(value) and 0.0 <= value <= 1.0):
                raise ValueError(f"{name} must be in [0, 1], got {value}")
        # the prior counts as PRIOR_WEIGHT episodes at first; then the weighted mean's rate
        rate = max(RECORD_RATE, 1.0 / (self.episodes + PRIOR_WEIGHT))
        return TrackRecord(
            self.episodes + 1,
            self.right + rate * (right - self.right),
            self.settled_at + rate * (settled_at - self.settled_at),
            self.confidently_wrong + rate * (confidently_wrong - self.confidently_wrong),
        )

    @property
    def trust(self) -> float:
        wrong = min(1.0, self.confidently_wrong / WRONG_SCALE)
        return self.right * (1.0 - self.settled_at / 2.0) * (1.0 - wrong)


def aggressiveness(difficulty: float, record: TrackRecord) -> float:
    """In [0, A_MAX]: 0 timid, 1 aggressive, more: bolder still."""
    earned = float(np.clip(record.trust / FULL_TRUST, 0.0, 1.0))
    return A_MAX * earned * (EASE + (1.0 - EASE) * float(np.clip(difficulty, 0.0, 1.0)))


def adaptive_arbitration(difficulty: float, record: TrackRecord) -> Arbitration:
    """The member of the family this task and record call for, from timid to past aggressive
    (module docstring: its bounds), yielding; its name says what was chosen
    (`adaptive:LOW:HIGH:ALPHA_MAX`), so a demo records it."""
    a = aggressiveness(difficulty, record)
    timid, bold = ARBITRATION_MODES["timid"], ARBITRATION_MODES["aggressive"]
    low = max(0.0, timid.low + a * (bold.low - timid.low))
    high = timid.high + a * (bold.high - timid.high)
    alpha_max = min(ALPHA_CAP, timid.alpha_max + a * (bold.alpha_max - timid.alpha_max))
    name = f"adaptive:{low:.3f}:{high:.3f}:{alpha_max:.3f}"
    return Arbitration(name, low, high, alpha_max, yields=YIELDS)


def record_of(scores: list[dict]) -> TrackRecord:
    """A user's record from their episodes' scores under the live predictor, oldest first
    (the `live` objects of their feedback reports)."""
    record = TrackRecord()
    for s in scores:
        record = record.updated(s["right"], s["settled_at"], s["confidently_wrong"])
    return record
