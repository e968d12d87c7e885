"""How intent-transparent a user's motion was, judged by the robot (the abstract's second
avenue): scores of an episode from the belief the user's own input gave, and what in the
motion misled the predictor.

Scores, from a belief over the goals at every tick (the user's input folded in by eq. 2;
never the blended command, or the robot's help would count as the user's clarity):

    settled_at          t_c: the fraction of the motion after which the top goal is the true
                        one and stays so (0 right from the start, 1 wrong at the end); the
                        primary score, 5-10x apart across strategies where legibility is not
    legibility          eq. 9 of Dragan, Lee & Srinivasa (HRI 2013) on the user's motion:
                        sum P(true goal | t) f(t) / sum f(t), f(t) = T - t
    confidently_wrong   the fraction of ticks at which a wrong goal was on top with P >= 0.7
    right               the fraction of ticks at which the true goal was on top

An episode is scored twice: under the belief the live predictor had (it learns this user's
weights), and under a frozen reference predictor replayed on the same input (default
weights), so that the user's progress and the robot's can be told apart.

The attribution: at the tick of peak confusion (the wrong goal most ahead of the true one in
log-odds), the log-odds log P(wrong)/P(true) is the sum of each tick's evidence,
-beta [dC*_wrong - dC*_true] (learners/intent/prediction.py), the forgetting and the cap left out.
Each tick's evidence is split by what moved: the user's input along x, y and z alone, and the
hand's turn alone (each change of the costs-to-go on its own, a first-order split). For each
of those four, the span of ticks whose evidence toward the wrong goal sums highest (a maximum
subarray), and the one of the four with the most is what misled the predictor.

What a clear motion would have scored: `expected_reach` walks from the episode's start along
the cheapest clear route to the true goal under the predictor's weights (learners/intent/routes.py:
by way of the grasp's pregrasp, around the scene's obstacles; a straight line to the
pregrasp under the default weights), at the user's own speed tick by tick and with the
user's own turns of the hand, until it arrives. Its scores are how early the robot could
have known: where two objects lie the same way from the start, even that reach is read late,
and a late reading there is the scene's, not the user's.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from learners.base.geometry import integrate_angular_velocity
from learners.intent.evaluation import settled_fraction
from learners.intent.prediction import GoalPredictor
from learners.intent.routes import RouteCost
from protocols.messages import MOTIONS  # what moved, in the attribution

CONFIDENT = 0.7


@dataclass(frozen=True)
class Scores:
    """One episode's transparency under one predictor."""

    settled_at: float
    legibility: float
    confidently_wrong: float
    right: float

    def as_dict(self) -> dict[str, float]:
        return asdict(self)


@dataclass(frozen=True)
class Attribution:
    """What moved the prediction toward the wrong goal before the peak of confusion."""

    peak_s: float  # time into the episode of the peak
    wrong_goal: int  # the goal the predictor favoured there over the true one
    motion: str  # one of MOTIONS
    start_s: float  # the span of the motion that did it
    end_s: float
    log_odds: float  # how far that span moved log P(wrong) / P(true) toward the wrong goal

    def as_dict(self) -> dict:
        return asdict(self)


def time_weighted_legibility(p_true: np.ndarray) -> float:
    """Eq. 9 with f(t) = T - t over uniformly spaced ticks: early belief weighs most."""
    ticks = len(p_true)
    if ticks == 0:
        return 0.0
    weights = np.arange(ticks, 0, -1, dtype=float)
    return float(weights @ p_true / weights.sum())


def scores(posterior: np.ndarray, goal: int) -> Scores:
    """The scores of a belief (ticks, goals) for an episode toward `goal`."""
    posterior = np.asarray(posterior, dtype=float)
    if posterior.ndim != 2 or not 0 <= goal < posterior.shape[1]:
        raise ValueError(f"need a (ticks, goals) belief and a goal among them, got {goal}")
    top = posterior.argmax(axis=1)
    wrong_and_sure = (top != goal) & (posterior.max(axis=1) >= CONFIDENT)
    return Scores(
        settled_fraction(top == goal),
        time_weighted_legibility(posterior[:, goal]),
        float(wrong_and_sure.mean()) if len(posterior) else 0.0,
        float(np.mean(top == goal)) if len(posterior) else 0.0,
    )


def replay(predictor: GoalPredictor, demo: dict) -> np.ndarray:
    """The belief `predictor` gives, tick by tick, on a recorded episode's own input
    (columns position, orientation, user_twist as arrays; dt)."""
    predictor.reset()
    twists = demo["user_twist"]
    out = np.empty((len(twists), len(predictor.goals)))
    for t, (position, orientation, twist) in enumerate(
        zip(demo["position"], demo["orientation"], twists, strict=True)
    ):
        out[t] = predictor.update(position, orientation, twist[:3], twist[3:], demo["dt"])
    return out


def expected_reach(predictor: GoalPredictor, demo: dict, goal: int, obstacles: tuple = ()) -> dict:
    """The episode as the reach the predictor's weights expect for `goal` (module
    docstring): columns time, position, orientation, user_twist as arrays, and dt, as many
    ticks as the user's or fewer (it stops on arrival)."""
    dt = float(demo["dt"])
    twists = np.asarray(demo["user_twist"], dtype=float)
    goals = predictor.goals
    first = int(goals.starts[goal])
    start = np.array(demo["position"][0], dtype=float)
    orientation = np.array(demo["orientation"][0], dtype=float)
    routes = RouteCost(predictor.cost.weights, goals, tuple(obstacles))
    indices = range(first, first + len(goals.goals[goal].grasps))
    _, _, points = routes.best_route(start, orientation, indices)
    legs = np.linalg.norm(np.diff(points, axis=0), axis=1)
    along = np.concatenate([[0.0], np.cumsum(legs)])
    walked = np.concatenate([[0.0], np.cumsum(np.linalg.norm(twists[:, :3], axis=1) * dt)])
    ticks = min(int(np.searchsorted(walked, along[-1])), len(twists))  # before arrival
    walked = np.minimum(walked[: ticks + 1], along[-1])
    path = np.column_stack([np.interp(walked, along, points[:, k]) for k in range(3)])
    orientations = [orientation]
    for twist in twists[: ticks - 1]:
        orientations.append(integrate_angular_velocity(orientations[-1], twist[3:], dt))
    linear = np.diff(path, axis=0) / dt
    return {
        "time": np.asarray(demo["time"], dtype=float)[:ticks],
        "position": path[:ticks],
        "orientation": np.array(orientations[:ticks]).reshape(ticks, 4),
        "user_twist": np.hstack([linear, twists[:ticks, 3:]]).reshape(ticks, 6),
        "dt": dt,
    }


def evidence_by_motion(predictor: GoalPredictor, demo: dict) -> np.ndarray:
    """Each tick's evidence for each goal, split by what moved: (ticks, MOTIONS, goals),
    -beta times the change of the goal's cost-to-go under that part of the input alone."""
    dt = demo["dt"]
    goals = predictor.goals
    ticks = len(demo["user_twist"])
    out = np.empty((ticks, len(MOTIONS), len(goals)))
    poses, quats = np.empty((len(MOTIONS) + 1, 3)), np.empty((len(MOTIONS) + 1, 4))
    for t in range(ticks):
        position, orientation = demo["position"][t], demo["orientation"][t]
        twist = demo["user_twist"][t]
        poses[:] = position
        quats[:] = orientation
        for axis in range(3):
            poses[1 + axis, axis] += twist[axis] * dt
        quats[4] = integrate_angular_velocity(orientation, np.asarray(twist[3:]), dt)
        to_go = goals.per_goal_min(predictor.cost.costs(poses, quats))
        out[t] = -predictor.beta * (to_go[1:] - to_go[0])
    return out


def _best_span(values: np.ndarray) -> tuple[float, int, int]:
    """The contiguous run with the largest sum (Kadane): (sum, first, last + 1)."""
    best, first, last = -np.inf, 0, 0
    running, start = 0.0, 0
    for i, v in enumerate(values):
        if running <= 0.0:
            running, start = 0.0, i
        running += float(v)
        if running > best:
            best, first, last = running, start, i + 1
    return best, first, last


def attribution(
    predictor: GoalPredictor, demo: dict, posterior: np.ndarray, goal: int
) -> Attribution | None:
    """What misled the predictor (module docstring), from the belief `posterior` it gave on
    the demo; None where the true goal was never behind another."""
    log_p = np.log(np.maximum(np.asarray(posterior, dtype=float), 1e-300))
    ahead = log_p - log_p[:, goal : goal + 1]
    ahead[:, goal] = -np.inf
    peak = int(np.argmax(ahead.max(axis=1))) if len(ahead) else 0
    if not len(ahead) or ahead[peak].max() <= 0.0:
        return None
    wrong = int(np.argmax(ahead[peak]))
    evidence = evidence_by_motion(predictor, demo)[: peak + 1]
    toward_wrong = evidence[:, :, wrong] - evidence[:, :, goal]  # (ticks, MOTIONS)
    spans = [_best_span(toward_wrong[:, m]) for m in range(len(MOTIONS))]
    motion = int(np.argmax([s[0] for s in spans]))
    amount, first, last = spans[motion]
    times = np.asarray(demo["time"], dtype=float)
    origin = float(times[0])
    end = float(times[last]) if last < len(times) else float(times[-1]) + demo["dt"]
    return Attribution(
        float(times[peak]) - origin,
        wrong,
        MOTIONS[motion],
        float(times[first]) - origin,
        end - origin,
        float(amount),
    )
