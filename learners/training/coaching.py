"""Feedback to the user after an episode: what the robot believed and when it knew, what in
the motion misled it, how this episode compares with the user's own, and one tip.

The scores and the attribution are learners/training/transparency.py's. The tip names the dominant
failure mode of the episode, in this order:

    never       the prediction was not right at the end of the motion
    sure_wrong  a wrong goal was on top with P >= 0.7 for at least SURE_WRONG of the ticks
                more than in the expected reach (a reach that headed for another object first)
    late        the prediction settled at least LATE of the motion later than in the expected
                reach (a reach that looked like another object's for a while: one axis at a
                time, a detour)
    clear       none of these

each judged against the reach the predictor expects for the goal (learners/training/transparency.py,
`expected_reach`: the steepest way down its cost-to-go, at the user's pace and with the
user's turns): what is late is late by more than the scene makes any reach, so that a user is
not told to change where no motion would be read sooner (two objects the same way from the
start), nor told all is clear where a straighter reach would have been read at once. LATE is
half the threshold first used on its own (0.3 of the motion): a direct reach with these users'
noise settles within about 0.1 of its noise-free reading, so 0.15 is past noise.

and says what to change from the attribution's motion: a leg along one axis that fitted the
other object as well ("on a diagonal"), a turn of the hand made early ("turn near the
object"). Only the top goal and its confidence are shown live by default (a study found
the full distribution did not consistently help); the strip here is the one place the
user sees the belief over the whole motion.

The user's own record (best and trend) is read under the frozen reference predictor, so a
robot that learns this user's way of moving does not pass for a user who got clearer.
"""

from __future__ import annotations

import numpy as np

from learners.intent.prediction import GoalPredictor
from learners.training.transparency import (
    Attribution,
    Scores,
    attribution,
    expected_reach,
    replay,
    scores,
)

STRIP_POINTS = 50
SURE_WRONG = 0.15
LATE = 0.15
TREND_EPISODES = 5


def strip(times: np.ndarray, p_true: np.ndarray, points: int = STRIP_POINTS) -> dict:
    """P(true goal) over the episode at `points` evenly spaced times (s from its start)."""
    times = np.asarray(times, dtype=float)
    if len(times) == 0:
        return {"times": [], "p_true": []}
    at = np.linspace(times[0], times[-1], min(points, len(times)))
    return {
        "times": [round(float(t - times[0]), 3) for t in at],
        "p_true": [round(float(p), 4) for p in np.interp(at, times, p_true)],
    }


def trend(history: list[float], latest: float) -> float | None:
    """The slope of t_c per episode over the last TREND_EPISODES (this one included), by
    least squares; None with fewer than three. Negative: getting clearer."""
    recent = [*history, latest][-TREND_EPISODES:]
    if len(recent) < 3:
        return None
    return float(np.polyfit(np.arange(len(recent)), recent, 1)[0])


def _what_to_change(found: Attribution | None, goal: str, names: tuple[str, ...]) -> str:
    if found is None:
        return f"head for the {goal} from the start"
    wrong = names[found.wrong_goal]
    span = f"{found.start_s:.1f}-{found.end_s:.1f} s"
    if found.motion == "turn":
        return (
            f"turn the hand once you are near the {goal}: turning it at {span} fitted the {wrong}"
        )
    return (
        f"move toward the {goal} on a diagonal: moving along {found.motion} at {span} "
        f"fitted the {wrong} as well"
    )


def tip(
    live: Scores,
    expected: Scores | None,
    found: Attribution | None,
    goal: int,
    names: tuple[str, ...],
) -> tuple[str, str]:
    """The dominant failure mode of an episode (module docstring) and what to say;
    `expected` the expected reach's scores (None: it had no ticks, the hand began at the
    goal, and the thresholds stand alone)."""
    target = names[goal]
    base = expected or Scores(0.0, 1.0, 0.0, 1.0)
    if live.settled_at >= 1.0 and base.settled_at < 1.0:
        return "never", (
            f"The robot did not see it was the {target} before you took it: "
            + _what_to_change(found, target, names)
            + "."
        )
    if live.confidently_wrong - base.confidently_wrong >= SURE_WRONG and found is not None:
        wrong = names[found.wrong_goal]
        return "sure_wrong", (
            f"For {live.confidently_wrong:.0%} of the motion the robot was sure you wanted the "
            f"{wrong}: " + _what_to_change(found, target, names) + "."
        )
    if live.settled_at - base.settled_at >= LATE:
        return "late", (
            f"The robot knew it was the {target} only {live.settled_at:.0%} into the motion "
            f"(a direct reach: {base.settled_at:.0%}): "
            + _what_to_change(found, target, names)
            + "."
        )
    if base.settled_at >= LATE:
        return "clear", (
            f"Clear: the robot knew it was the {target} {live.settled_at:.0%} into the motion; "
            f"even a direct reach is read only {base.settled_at:.0%} in, as other objects lie "
            "the same way."
        )
    return "clear", (
        f"Clear: the robot knew it was the {target} {live.settled_at:.0%} into the motion."
    )


def attribution_text(found: Attribution, goal: int, names: tuple[str, ...]) -> str:
    """The attribution in words, e.g. 'from 0.0 to 1.2 s you moved along x, which fits the
    mug as well as the box'."""
    what = "turned the hand" if found.motion == "turn" else f"moved along {found.motion}"
    return (
        f"from {found.start_s:.1f} to {found.end_s:.1f} s you {what}, which fits the "
        f"{names[found.wrong_goal]} as well as the {names[goal]}"
    )


def report(
    goal: int,
    names: tuple[str, ...],
    times: np.ndarray,
    live_posterior: np.ndarray,
    live: Scores,
    reference: Scores,
    expected: Scores | None,
    found: Attribution | None,
    history: list[float],
) -> dict:
    """An episode's feedback (the body of assist.feedback/1 less its ids): `history` is the
    user's earlier episodes' t_c under the reference predictor, oldest first."""
    kind, text = tip(live, expected, found, goal, names)
    return {
        "goal": goal,
        "goal_name": names[goal],
        "duration_s": float(times[-1] - times[0]) if len(times) else 0.0,
        "strip": strip(times, np.asarray(live_posterior)[:, goal]),
        "live": live.as_dict(),
        "reference": reference.as_dict(),
        "expected": None if expected is None else expected.as_dict(),
        "attribution": None
        if found is None
        else {
            **found.as_dict(),
            "wrong_name": names[found.wrong_goal],
            "text": attribution_text(found, goal, names),
        },
        "best_settled_at": min(history) if history else None,
        "trend": trend(history, reference.settled_at),
        "episodes_scored": len(history) + 1,
        "tip_kind": kind,
        "tip": text,
    }


def episode_feedback(
    demo: dict,
    goal: int,
    live: GoalPredictor,
    reference: GoalPredictor,
    history: list[float],
    obstacles: tuple = (),
) -> dict:
    """The feedback on a recorded episode toward `goal` (the demo's columns time, position,
    orientation, user_twist and posterior, as lists or arrays; dt): scored on the belief the
    live predictor had (its recorded posterior) and on the reference predictor's replay; the
    attribution and the expected reach (around `obstacles`, the scene's) under the live one,
    `live` being a predictor like the one that assisted."""
    columns = {
        name: np.asarray(demo[name], dtype=float)
        for name in ("time", "position", "orientation", "user_twist", "posterior")
    }
    episode = {**columns, "dt": float(demo["dt"])}
    posterior = columns["posterior"].reshape(len(columns["time"]), -1)
    names = live.goals.names
    found = attribution(live, episode, posterior, goal)
    reach = expected_reach(live, episode, goal, obstacles)
    expected = scores(replay(live, reach), goal) if len(reach["time"]) else None
    return report(
        goal,
        names,
        columns["time"],
        posterior,
        scores(posterior, goal),
        scores(replay(reference, episode), goal),
        expected,
        found,
        history,
    )
