"""Every v1 message: its schema id, fields, units and ranges (docs/protocol.md has the prose).

Units: metres, seconds, radians; quaternions are x, y, z, w; twists are
[vx, vy, vz, wx, wy, wz] of the grasp point, in the robot's base frame.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from datetime import UTC, datetime

from protocols.schema import MAX_BYTES, Field, Schema

MAX_LINEAR = 1.0  # m/s per component: beyond this a twist is refused, not clamped
MAX_ANGULAR = 3.0  # rad/s per component
CLOCKS = ("real", "sim")
# The kinds of scene a session may ask for (the `difficulty` field): easy and hard are the
# study's tasks; wall, scenes for learning how a user moves.
SCENE_KINDS = ("easy", "hard", "wall", "legibility")
OUTCOMES = ("closed", "restarted", "ended", "cut_short")  # cut_short: its service died
SESSION_OUTCOMES = ("running", "ended")
STATUSES = ("assisting", "holding", "over")
# the robot's P: the straight line, CHOMP's trajectory, or motion this user reads early (legible)
POLICIES = ("straight", "optimised", "legible")
GOAL_WEIGHTS = "goal-weights"  # the goal-learner's model: a user's cost weights
OBSERVER = "observer"  # the legibility service's model: how a user reads the robot's motion
MODEL_KINDS = (GOAL_WEIGHTS, OBSERVER)


def timestamp() -> str:
    """Now, as every time on the wire and in the store is written: ISO 8601, UTC."""
    return datetime.now(UTC).isoformat(timespec="microseconds")


_linear = Field("vector", length=3, low=-MAX_LINEAR, high=MAX_LINEAR)
_twist = Field(
    "vector",
    length=6,
    low=(*[-MAX_LINEAR] * 3, *[-MAX_ANGULAR] * 3),
    high=(*[MAX_LINEAR] * 3, *[MAX_ANGULAR] * 3),
)
_tick = Field("int", low=0)
_stamp = Field("int", required=False, low=0)

INPUT = Schema(
    "assist.input",
    1,
    {
        "linear": _linear,
        "angular": Field(
            "vector",
            length=3,
            low=-MAX_ANGULAR,
            high=MAX_ANGULAR,
            required=False,
            default=[0.0, 0.0, 0.0],
        ),
        "close": Field("bool", required=False, default=False),
        "tick": Field("int", required=False, low=0),
        "sent_ns": _stamp,
        # the client's count of its inputs in this session (0, 1, ...): a query naming it in
        # `after` is handled once every input up to it is (docs/protocol.md, Order)
        "seq": Field("int", required=False, low=0),
    },
)

COMMAND = Schema(
    "assist.command",
    1,
    {
        "episode": Field("int", low=0),
        "tick": _tick,
        "twist": Field(
            "vector",
            length=6,
            low=_twist.low,
            high=_twist.high,
            required=False,
            nullable=True,
        ),
        "joints": Field("vector", length=7, required=False, nullable=True),
        "close": Field("bool", required=False, default=False),
        # with joints: the gripper's opening to move to (m), in place of open or closed
        "aperture": Field("number", required=False, nullable=True, low=0.0, high=0.08),
        "sent_ns": _stamp,
    },
)

STATE = Schema(
    "assist.state",
    1,
    {
        "episode": Field("int", low=0),
        "tick": _tick,
        "time": Field("number", low=0.0),
        "joints": Field("vector", length=7),
        "position": Field("vector", length=3),
        "orientation": Field("vector", length=4),
        "linear_velocity": Field("vector", length=3),
        "aperture": Field("number", low=0.0),
        "holding": Field("bool"),
        "clock": Field("str", choices=CLOCKS),
    },
)

BELIEF = Schema(
    "assist.belief",
    1,
    {
        "episode": Field("int", low=0),
        "tick": _tick,
        "posterior": Field("vector", low=0.0, high=1.0),
        "predicted": Field("int", low=0),
        "confidence": Field("number", low=0.0, high=1.0),
        "alpha": Field("number", low=0.0, high=1.0),
        "status": Field("str", choices=STATUSES),
    },
)

ERROR = Schema(
    "assist.error",
    1,
    {
        "service": Field("str"),
        "code": Field("str"),
        "message": Field("str"),
        "key": Field("str"),
        "count": Field("int", low=1),
    },
)

GRASP = Schema(
    "grasp",
    0,
    {
        "position": Field("vector", length=3),
        "orientation": Field("vector", length=4),
        "approach": Field("vector", length=3),
    },
)
BOX = Schema(
    "box",
    0,
    {
        "name": Field("str"),
        "center": Field("vector", length=3),
        "half_extents": Field("vector", length=3, low=0.0),
        "yaw": Field("number"),
        "color": Field("vector", length=4, low=0.0, high=1.0),
    },
)
OBJECT = Schema(
    "object", 0, {"box": Field("object", item=BOX), "grasps": Field("list", item=GRASP)}
)
CAMERA = Schema(  # where a person watched from: a page's fixed view, stored with the answer
    "camera",
    0,
    {
        "position": Field("vector", length=3, low=-10.0, high=10.0),  # m, base frame
        "target": Field("vector", length=3, low=-10.0, high=10.0),  # m, where it looks
        "fov": Field("number", low=10.0, high=120.0),  # vertical, degrees
    },
)
# A study's trial (issue 28): the participant's target, told to them or not, recorded with the
# demo; and, for the robot-wrong condition, the goal the robot's belief is biased toward for
# the first `until` of the way (learners/intent/scripted.py says exactly how)
WRONG = Schema(
    "wrong",
    0,
    {
        "goal": Field("int", low=0),
        "until": Field("number", required=False, default=0.6, low=0.01, high=1.0),
        "bias": Field("number", required=False, default=4.0, low=0.1, high=50.0),  # nats
    },
)
TRIAL = Schema(
    "trial",
    0,
    {
        "target": Field("int", low=0),
        "wrong": Field("object", item=WRONG, required=False, nullable=True),
    },
)
SCENE = Schema(
    "scene",
    0,
    {
        "seed": Field("int"),
        "difficulty": Field("str", choices=SCENE_KINDS),
        "objects": Field("list", item=OBJECT),
        "obstacles": Field("list", item=BOX),
        # objects no grasp reaches: not goals, still boxes in the way
        "unreachable": Field("list", item=BOX, required=False, default=[]),
        "start_position": Field("vector", length=3),
        "start_orientation": Field("vector", length=4),
    },
)
SCENE_REPLY = Schema("assist.scene", 1, {"scene": Field("object", item=SCENE)})
STATE_BODY = Schema("state", 0, {k: v for k, v in STATE.fields.items()})

SESSION_START = Schema(
    "assist.session.start",
    1,
    {
        "session": Field("str", required=False),
        "seed": Field("int", required=False, default=0, low=0),
        "difficulty": Field("str", required=False, default="easy", choices=SCENE_KINDS),
        "arbitration": Field("str", required=False, default="timid"),
        "clock": Field("str", required=False, default="real", choices=CLOCKS),
        # at most what the scene kind holds (easy 6, hard 7, wall 5): the robot checks
        "min_goals": Field("int", required=False, default=3, low=1, high=8),
        "policy": Field("str", required=False, default="straight", choices=POLICIES),
        # where the person watches from (a browser page's fixed view): kept in the session's
        # record and in each of its demos
        "camera": Field("object", item=CAMERA, required=False),
        "trial": Field("object", item=TRIAL, required=False),  # the first episode's
    },
)


def _start_default(name: str):
    return SESSION_START.fields[name].default


@dataclass(frozen=True)
class SessionOptions:
    """What a session is started with: the fields of `assist.session.start/1`, its defaults
    read from that schema. One object from the command line (or a test) to the wire, and
    from the wire into the assist service."""

    session: str | None = _start_default("session")
    seed: int = _start_default("seed")
    difficulty: str = _start_default("difficulty")
    arbitration: str = _start_default("arbitration")
    clock: str = _start_default("clock")
    min_goals: int = _start_default("min_goals")
    policy: str = _start_default("policy")
    camera: dict | None = None
    trial: dict | None = None  # the first episode's; each next one's comes with its start

    def message(self) -> bytes:
        """The `assist.session.start/1` payload (a session name left out: the service draws one)."""
        fields = {k: v for k, v in asdict(self).items() if v is not None}
        return SESSION_START.dump(**fields)

    @classmethod
    def parse(cls, payload: bytes) -> SessionOptions:
        """From an `assist.session.start/1` payload (ProtocolError when it is not one)."""
        return cls(**SESSION_START.parse(payload))


SESSION_STARTED = Schema(
    "assist.session.started",
    1,
    {
        "user": Field("str"),
        "session": Field("str"),
        "episode": Field("int", low=0),
        "keys": Field("any"),
        "scene": Field("object", item=SCENE),
        "state": Field("object", item=STATE_BODY),
        "control_hz": Field("number", low=1.0),
        "arbitration": Field("str"),
        "clock": Field("str", choices=CLOCKS),
        "model_version": Field("int", nullable=True),
        # the P the session has: a legible one asked for with no observer model is optimised
        "policy": Field("str", choices=POLICIES),
        "observer_version": Field("int", required=False, nullable=True),  # a legible P's
    },
)

# a session as its owner publishes it for the other assist instances (services/owners.py):
# what one of them needs to take the session over if its owner goes
HANDOVER = Schema(
    "assist.handover",
    1,
    {
        "owner": Field("str"),  # the owning instance
        "start": Field("object", item=Schema("session_options", 0, dict(SESSION_START.fields))),
        "episode": Field("int", low=0),
        "arbitration": Field("str"),  # the running episode's, as asked for
        "started_at": Field("str"),
    },
)

_after = Field("int", required=False, low=0)  # the seq of the client's last input before it
EPISODE_START = Schema(
    "assist.episode.start",
    1,
    {
        "arbitration": Field("str", required=False),
        "after": _after,
        "trial": Field("object", item=TRIAL, required=False),
    },
)
EPISODE_STARTED = Schema(
    "assist.episode.started",
    1,
    {
        "episode": Field("int", low=0),
        "arbitration": Field("str"),
        "state": Field("object", item=STATE_BODY),
        "model_version": Field("int", nullable=True),
    },
)

SESSION_END = Schema("assist.session.end", 1, {"after": _after})
SESSION_ENDED = Schema(
    "assist.session.ended",
    1,
    {"user": Field("str"), "session": Field("str"), "episodes": Field("int", low=0)},
)

DEMO = Schema(
    "assist.demo",
    1,
    {
        "demo_id": Field("str"),  # unique: the learner stores a demo id once
        "user": Field("str"),
        "session": Field("str"),
        "episode": Field("int", low=0),
        "outcome": Field("str", choices=OUTCOMES),
        "at_goal": Field("int", nullable=True),
        "ticks": Field("int", low=0),
        "dt": Field("number", low=0.0),
        "arbitration": Field("str"),
        "clock": Field("str", choices=CLOCKS),
        "goals": Field("list", item=Field("str")),
        "scene": Field("object", item=SCENE),
        "model_version": Field("int", nullable=True),
        "time": Field("vector"),
        "position": Field("list", item=Field("vector", length=3)),
        "orientation": Field("list", item=Field("vector", length=4)),
        "user_twist": Field("list", item=Field("vector", length=6)),
        "command_twist": Field("list", item=Field("vector", length=6)),
        "posterior": Field("list", item=Field("vector")),
        "alpha": Field("vector"),
        # the arm's joints and the fingers' opening at each input (demos recorded before
        # they were kept lack them)
        "joints": Field("list", item=Field("vector", length=7), required=False, nullable=True),
        "aperture": Field("vector", required=False, nullable=True),
        # the robot's part of each command (the user's is command_twist minus it); demos
        # recorded before it was kept lack it, and were blended: alpha P
        "robot_twist": Field("list", item=Field("vector", length=6), required=False, nullable=True),
        # s, the dt each input's belief was updated with (the real clock's are measured);
        # absent: every tick had `dt` (demos recorded before it was kept)
        "tick_dt": Field("vector", required=False, nullable=True, low=0.0),
        # where the person watched from, as the session was started with (null: not given)
        "camera": Field("object", item=CAMERA, required=False, nullable=True),
        # the study's trial the episode was (its target, the robot made wrong), if it was one
        "trial": Field("object", item=TRIAL, required=False, nullable=True),
    },
)

# The goal-learner's answer to a demo delivered on @learner/<user>/<session>/demo: sent only
# once the demo is stored; `duplicate`: it had been stored before (nothing learned again).
DEMO_ACK = Schema(
    "assist.demo.ack",
    1,
    {
        "demo_id": Field("str"),
        "duplicate": Field("bool"),
        "version": Field("int", nullable=True),  # the model version it made, if any
    },
)

SESSION_RECORD = Schema(
    "assist.session.record",
    1,
    {
        "user": Field("str"),
        "session": Field("str"),
        "seed": Field("int", low=0),
        "difficulty": Field("str", choices=SCENE_KINDS),
        "arbitration": Field("str"),
        "policy": Field("str", choices=POLICIES),
        "clock": Field("str", choices=CLOCKS),
        "scene": Field("object", item=SCENE),
        "started_at": Field("str"),
        "ended_at": Field("str", nullable=True),
        "outcome": Field("str", choices=SESSION_OUTCOMES),
        "episodes": Field("int", low=0),
        "camera": Field("object", item=CAMERA, required=False, nullable=True),
    },
)

# Robot control (the assist service is the robot's only client for these).
ROBOT_OPEN = Schema(
    "assist.robot.open",
    1,
    {
        "seed": Field("int", low=0),
        "difficulty": Field("str", choices=SCENE_KINDS),
        "clock": Field("str", choices=CLOCKS),
        "min_goals": Field("int", low=1, high=8),
        "episode": Field("int", required=False, default=0, low=0),
        "resume": Field("object", item=STATE_BODY, required=False, nullable=True),
        # the service instance whose session it is: its liveliness gone, the world is freed
        "owner": Field("str", required=False, nullable=True),
    },
)
# another assist instance takes a session over: the world as it is, now the asker's
ROBOT_ADOPT = Schema("assist.robot.adopt", 1, {"owner": Field("str")})
ROBOT_OPENED = Schema(
    "assist.robot.opened",
    1,
    {"scene": Field("object", item=SCENE), "state": Field("object", item=STATE_BODY)},
)
ROBOT_RESET = Schema("assist.robot.reset", 1, {"episode": Field("int", low=0)})
ROBOT_STATE = Schema("assist.robot.state", 1, {"state": Field("object", item=STATE_BODY)})
EMPTY = Schema("assist.empty", 1, {})

# Replies whose fields are figures and counters (stats, a closed world): any JSON object.
STATS = Schema("stats", 0, {}, strict=False)

MODEL = Schema(
    "assist.model",
    1,
    {
        "user": Field("str"),
        "kind": Field("str"),
        "version": Field("int", low=1),
        "params": Field("any"),
        "metrics": Field("any"),
        "created_at": Field("str"),
        "current": Field("bool"),
        # the store's row id of the demo a goal model version was learned from
        "learned_from": Field("int", nullable=True, required=False),
    },
)
MODEL_HISTORY = Schema(
    "assist.model.history", 1, {"user": Field("str"), "models": Field("list", item=Field("any"))}
)


# --- the legibility service: guessing sessions -------------------------------------------
GUESS_MODES = ("active", "random")  # how the next snippet is chosen
MAX_GUESS_QUERIES = 200
PROBE_MOTIONS = ("predictable", "legible")  # a probe's motion: the straight line, or legible

# a held-out probe instead of queries: one motion to `goal`, made as `motion` says (legible:
# for the user's observer model now), shown whole and answered when sure; not learned from
PROBE = Schema(
    "probe",
    0,
    {
        "motion": Field("str", choices=PROBE_MOTIONS),
        "goal": Field("int", low=0),  # an index into the scene's objects
    },
)

GUESSING_START = Schema(
    "assist.guessing.start",
    1,
    {
        "seed": Field("int", required=False, default=0, low=0),  # the legibility scene's
        "queries": Field("int", required=False, default=30, low=1, high=MAX_GUESS_QUERIES),
        "mode": Field("str", required=False, default="active", choices=GUESS_MODES),
        # end early once the belief's cue weights are this sure (their largest posterior
        # standard deviation at or below it; 0: never)
        "sure": Field("number", required=False, default=0.0, low=0.0, high=1.0),
        # "press when sure": each snippet is the whole motion; the user stops it once sure
        # and answers with the time (pressed_at), or not sure at its end
        "press": Field("bool", required=False, default=False),
        # the robot service plays each snippet in a world of this session, for a viewer
        "play": Field("bool", required=False, default=True),
        "probe": Field("object", item=PROBE, required=False),
    },
)
SNIPPET = Schema(
    "snippet",
    0,
    {
        "query": Field("int", low=0),  # answer it by this id
        "times": Field("list", item=Field("number", low=0.0)),
        "joints": Field("list", item=Field("vector", length=7)),
        "positions": Field("list", item=Field("vector", length=3)),
        "approach": Field("list", item=Field("vector", length=3)),
        "aperture": Field("list", item=Field("number", low=0.0)),
        "stop_s": Field("number", low=0.0),  # the motion is shown up to here
        "press": Field("bool", required=False, default=False),  # answer with pressed_at
    },
)
GUESSING_STARTED = Schema(
    "assist.guessing.started",
    1,
    {
        "scene": Field("object", item=SCENE),
        "model_version": Field("int", required=False, low=1),  # the one resumed from
        "queries": Field("int", low=1),
        "snippet": Field("object", item=SNIPPET),
    },
)
GUESS = Schema(
    "assist.guess",
    1,
    {
        "query": Field("int", low=0),
        "goal": Field("int", required=False, low=0),  # an index into the scene's objects
        "not_sure": Field("bool", required=False, default=False),
        "confidence": Field("number", required=False, default=1.0, low=0.0, high=1.0),
        # a press-when-sure snippet's answer: when the user stopped it (s into the motion,
        # at most its stop_s); given for those snippets only
        "pressed_at": Field("number", required=False, low=0.0),
        "camera": Field("object", item=CAMERA, required=False),  # the view it was seen from
    },
)
# a guessing session ended early by its client: what was answered is kept, its world closed
GUESSING_STOP = Schema("assist.guessing.stop", 1, {})
GUESSING_STOPPED = Schema("assist.guessing.stopped", 1, {"answered": Field("int", low=0)})
GUESS_REPLY = Schema(
    "assist.guess.reply",
    2,  # 2: the weights are the cue bank's eight (1: the three cues)
    {
        # the version this guess made; a probe's: the one its motion was made for (absent
        # for a user with none: made for the prior)
        "model_version": Field("int", required=False, low=1),
        "answered": Field("int", low=1),
        "weights": Field("vector", length=8),  # the belief's mean cue weights now, BANK's order
        "done": Field("bool"),
        "snippet": Field("object", item=SNIPPET, required=False),  # the next, unless done
    },
)


# --- feedback to the user after each episode (the goal-learner) --------------------------
MOTIONS = (
    "x",
    "y",
    "z",
    "turn",
)  # what moved, in an attribution (learners/training/transparency.py)
TIP_KINDS = ("never", "sure_wrong", "late", "clear")  # an episode's dominant failure mode
_fraction = Field("number", low=0.0, high=1.0)
TRANSPARENCY = Schema(
    "transparency",
    0,
    {
        "settled_at": _fraction,
        "legibility": _fraction,
        "confidently_wrong": _fraction,
        "right": _fraction,
    },
)
ATTRIBUTION = Schema(
    "attribution",
    0,
    {
        "peak_s": Field("number", low=0.0),  # s into the episode: the peak of confusion
        "wrong_goal": Field("int", low=0),
        "wrong_name": Field("str"),
        "motion": Field("str", choices=MOTIONS),
        "start_s": Field("number", low=0.0),
        "end_s": Field("number", low=0.0),
        "log_odds": Field("number"),  # toward the wrong goal, over the span
        "text": Field("str"),
    },
)
FEEDBACK = Schema(
    "assist.feedback",
    1,
    {
        "user": Field("str"),
        "session": Field("str"),
        "episode": Field("int", low=0),
        "demo_id": Field("str"),
        "goal": Field("int", low=0),  # the object the user took: the episode's true goal
        "goal_name": Field("str"),
        "duration_s": Field("number", low=0.0),
        # P(true goal) under the live predictor at evenly spaced times (s from the start)
        "strip": Field("any"),
        "live": Field("object", item=TRANSPARENCY),  # under the predictor that assisted
        "reference": Field("object", item=TRANSPARENCY),  # under the default weights
        # the live predictor's scores of the reach it expects for the goal (absent in reports
        # stored before it was added; null where the hand began at the goal)
        "expected": Field("object", item=TRANSPARENCY, nullable=True, required=False),
        "attribution": Field("object", item=ATTRIBUTION, nullable=True),
        # the user's earlier episodes: best t_c (reference) and its trend per episode
        "best_settled_at": Field("number", nullable=True),
        "trend": Field("number", nullable=True),
        "episodes_scored": Field("int", low=1),
        "tip_kind": Field("str", choices=TIP_KINDS),
        "tip": Field("str"),
        "created_at": Field("str"),
    },
)
FEEDBACK_HISTORY = Schema(
    "assist.feedback.history",
    1,
    {"user": Field("str"), "reports": Field("list", item=Field("object", item=FEEDBACK))},
)
# How the predictor has done for a user (learners/assist/adaptive.py), what `adaptive` arbitration
# reads: the reply of <user>/feedback/record
RECORD = Schema(
    "assist.record",
    1,
    {
        "user": Field("str"),
        "episodes": Field("int", low=0),
        "right": _fraction,
        "settled_at": _fraction,
        "confidently_wrong": _fraction,
        "trust": _fraction,
    },
)


# what the services take from clients, at most this many bytes each (a 1 MB string is
# refused unread; a demo of 100,000 ticks is about 30 MB)
for _schema, _limit in (
    (INPUT, 8_192),
    (COMMAND, 8_192),
    (STATE, 65_536),
    (SESSION_START, 16_384),
    (EPISODE_START, 8_192),
    (SESSION_END, 8_192),
    (SESSION_RECORD, 65_536),
    (ROBOT_OPEN, 65_536),
    (ROBOT_RESET, 8_192),
    (GUESSING_START, 8_192),
    (GUESS, 8_192),
    (GUESSING_STOP, 8_192),
    (DEMO, 64_000_000),
):
    MAX_BYTES[_schema.id] = _limit
