"""Physical sense of what a message says, beyond its schema: what the goal-learner checks
before it stores or learns from a demo or a session record (issue 29). A schema says a
demo's posterior is a list of vectors; only here is it said that each row is a
distribution over the scene's goals, that time does not run backwards and that the hand
stays within the arm's reach. Each refusal names what is wrong (docs/protocol.md, *Errors*).
"""

from __future__ import annotations

from datetime import datetime

import numpy as np

from protocols.schema import ProtocolError

MAX_TEXT = 256  # characters in any free string of a demo or record (ids, names, a spec)
MAX_TICKS = 100_000  # a demo's rows: over 16 minutes at the control rate
MAX_EPISODES = 1_000_000  # a session's
DT_RANGE_S = (1e-3, 0.1)  # the control period a demo may say it ran at (100 Hz: 0.01 s)
MAX_TICK_DT_S = 0.1  # the dt a tick's belief was updated with (the real clock's capped at 0.05)
REACH_M = 1.2  # the grasp point from the arm's base (a Panda reaches 0.855 m; the hand adds)
SUM_TOLERANCE = 1e-3  # a posterior row's sum from 1; a quaternion's norm from 1
# a demo's columns: each has a row per tick
ROW_COLUMNS = ("time", "position", "orientation", "user_twist", "command_twist", "posterior")
ROW_COLUMNS_OPTIONAL = ("alpha", "joints", "aperture", "robot_twist", "tick_dt")


def _refuse(code: str, message: str):
    raise ProtocolError(code, message)


def check_text(name: str, value: str | None) -> None:
    """A bounded string without control characters (they forge log lines and CSV rows)."""
    if value is None:
        return
    if len(value) > MAX_TEXT:
        _refuse("out_of_range", f"{name} is {len(value)} characters, more than {MAX_TEXT}")
    if any(ord(c) < 32 or ord(c) == 127 for c in value):
        _refuse("out_of_range", f"{name} holds a control character")


def check_demo(demo: dict) -> None:
    """A demo a learner can take: a trajectory of `ticks` rows in every column, time not
    running backwards, the control period and each tick's dt in bounds, every posterior row
    a distribution over the scene's goals, alpha in [0, 1], unit quaternions, the hand within
    the arm's reach, a goal that is one of the scene's, bounded strings."""
    ticks = demo["ticks"]
    if ticks < 2:
        _refuse("out_of_range", f"a demo of {ticks} ticks has no trajectory")
    if ticks > MAX_TICKS:
        _refuse("out_of_range", f"a demo of {ticks} ticks is more than {MAX_TICKS}")
    for name in ("demo_id", "arbitration"):
        check_text(name, demo[name])
    for name in demo["goals"]:
        check_text("a goal's name", name)
    goals = len(demo["scene"]["objects"])
    if len(demo["goals"]) != goals:
        _refuse("wrong_schema", "the demo's goals and its scene's objects differ")
    if demo["at_goal"] is not None and not 0 <= demo["at_goal"] < goals:
        at = demo["at_goal"]
        _refuse("out_of_range", f"at_goal {at} is not one of the scene's {goals} goals")
    if demo["episode"] > MAX_EPISODES:
        _refuse("out_of_range", f"episode {demo['episode']} is more than {MAX_EPISODES}")
    if demo["model_version"] is not None and demo["model_version"] < 1:
        _refuse("out_of_range", f"model_version {demo['model_version']}: versions start at 1")
    low, high = DT_RANGE_S
    if not low <= demo["dt"] <= high:
        dt = demo["dt"]
        _refuse("out_of_range", f"dt {dt} s is outside the control period's [{low}, {high}]")
    for name in ROW_COLUMNS + ROW_COLUMNS_OPTIONAL:
        column = demo.get(name)
        if column is None and name in ROW_COLUMNS_OPTIONAL:
            continue
        if len(column) != ticks:
            _refuse("out_of_range", f"{name} has {len(column)} rows, the demo {ticks} ticks")
    time = np.asarray(demo["time"], dtype=float)
    if np.any(np.diff(time) < 0):
        _refuse("out_of_range", "time runs backwards in the demo")
    if demo.get("tick_dt") is not None:
        tick_dt = np.asarray(demo["tick_dt"], dtype=float)
        if np.any(tick_dt > MAX_TICK_DT_S):
            _refuse("out_of_range", f"a tick_dt is above {MAX_TICK_DT_S} s")
    posterior = demo["posterior"]
    if any(len(row) != goals for row in posterior):
        _refuse("wrong_schema", f"a posterior row is not over the scene's {goals} goals")
    rows = np.asarray(posterior, dtype=float)
    if np.any(rows < 0) or np.any(np.abs(rows.sum(axis=1) - 1.0) > SUM_TOLERANCE):
        _refuse("out_of_range", "a posterior row is not a distribution (>= 0, summing to 1)")
    if demo.get("alpha") is not None:
        alpha = np.asarray(demo["alpha"], dtype=float)
        if np.any(alpha < 0) or np.any(alpha > 1):
            _refuse("out_of_range", "alpha is outside [0, 1]")
    norms = np.linalg.norm(np.asarray(demo["orientation"], dtype=float), axis=1)
    if np.any(np.abs(norms - 1.0) > SUM_TOLERANCE):
        _refuse("out_of_range", "an orientation is not a unit quaternion")
    reach = np.linalg.norm(np.asarray(demo["position"], dtype=float), axis=1)
    if np.any(reach > REACH_M):
        _refuse("out_of_range", f"the hand is {reach.max():.2f} m from the base, past {REACH_M}")


def check_session_record(record: dict) -> None:
    """A session record that can be kept: ISO times, its end not before its start,
    bounded counts and strings."""
    check_text("arbitration", record["arbitration"])
    started = _when("started_at", record["started_at"])
    if record["ended_at"] is not None:
        ended = _when("ended_at", record["ended_at"])
        if ended < started:
            _refuse("out_of_range", "ended_at is before started_at")
    if record["episodes"] > MAX_EPISODES:
        _refuse("out_of_range", f"episodes {record['episodes']} is more than {MAX_EPISODES}")


def _when(name: str, text: str) -> datetime:
    check_text(name, text)
    try:
        moment = datetime.fromisoformat(text)
    except ValueError:
        _refuse("out_of_range", f"{name} {text[:40]!r} is not an ISO 8601 time")
    if moment.tzinfo is None:
        _refuse("out_of_range", f"{name} has no time zone")
    return moment
