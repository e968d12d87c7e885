"""The key space, all under `assist/v1` (who publishes -> who listens):

    <user>/@start                    queryable  start a session         (assist)
    <user>/<session>/input           put        user twist + gripper    (client -> assist)
    <user>/<session>/command         put        blended command         (assist -> robot)
    <user>/<session>/state           put        joint + hand state      (robot -> all)
    <user>/<session>/belief          put        posterior, alpha        (assist -> user)
    <user>/<session>/demo            put        a finished episode      (assist -> learners)
    <user>/<session>/error           put        refused messages        (services -> sender)
    <user>/<session>/episode         queryable  start the next episode  (assist)
    <user>/<session>/end             queryable  end the session         (assist)
    <user>/<session>/scene           queryable  goals, grasps, obstacles (robot)
    <user>/model/current|history     queryable  the user's learned model (goal-learner)
    <user>/model/updated             put        a new model version      (goal-learner)
    @robot/<user>/<session>/<verb>   queryable  open|reset|close|stats  (robot, for assist)
    @<service>/stats                 queryable  a service's counters
    @alive/<service>/<instance>      liveliness tokens

Chunks starting with `@` are verbatim in Zenoh: `*` never matches them, so service keys never
collide with user or session names (which may not start with `@`).
"""

from __future__ import annotations

import re

from protocols import VERSION
from protocols.schema import ProtocolError

PREFIX = f"assist/{VERSION}"
SESSION_TOPICS = (
    "input",
    "command",
    "state",
    "belief",
    "demo",
    "error",
    "episode",
    "end",
    "scene",
)
ROBOT_VERBS = ("open", "reset", "close", "stats")
NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$")
ALIVE = f"{PREFIX}/@alive"


def check_name(kind: str, name: str) -> str:
    """User and session names: 1-64 of letters, digits, `_ . -`, not starting with `@`."""
    if not isinstance(name, str) or not NAME.match(name):
        raise ProtocolError(
            "bad_key", f"{kind} {name!r} must be 1-64 letters, digits, '_', '.' or '-'"
        )
    if kind == "session" and name in RESERVED_SESSIONS:
        raise ProtocolError("bad_key", f"session name {name!r} is reserved")
    return name


MODEL_QUERIES = ("current", "history")
RESERVED_SESSIONS = ("model",)  # <user>/model/** is the learner's


def model_key(user: str, what: str) -> str:
    if what not in (*MODEL_QUERIES, "updated"):
        raise ValueError(f"unknown model key {what!r}")
    return f"{PREFIX}/{user}/model/{what}"


def parse_model_key(key: str) -> tuple[str, str]:
    parts = str(key).split("/")
    if len(parts) != 5 or parts[3] != "model" or parts[4] not in MODEL_QUERIES:
        raise ProtocolError("bad_key", f"{key!r} is not {PREFIX}/<user>/model/current|history")
    return check_name("user", parts[2]), parts[4]


def session_key(user: str, session: str, topic: str) -> str:
    if topic not in SESSION_TOPICS:
        raise ValueError(f"unknown session topic {topic!r}")
    return f"{PREFIX}/{user}/{session}/{topic}"


def session_keys(user: str, session: str) -> dict[str, str]:
    return {topic: session_key(user, session, topic) for topic in SESSION_TOPICS}


def all_sessions(topic: str) -> str:
    """The key expression matching one topic of every session."""
    return f"{PREFIX}/*/*/{topic}"


def parse_session_key(key: str) -> tuple[str, str, str]:
    """(user, session, topic) of a session key; ProtocolError("bad_key") otherwise."""
    parts = str(key).split("/")
    if len(parts) != 5 or "/".join(parts[:2]) != PREFIX or parts[4] not in SESSION_TOPICS:
        raise ProtocolError("bad_key", f"{key!r} is not {PREFIX}/<user>/<session>/<topic>")
    return check_name("user", parts[2]), check_name("session", parts[3]), parts[4]


def start_key(user: str) -> str:
    return f"{PREFIX}/{user}/@start"


START_ALL = f"{PREFIX}/*/@start"


def parse_start_key(key: str) -> str:
    parts = str(key).split("/")
    if len(parts) != 4 or parts[3] != "@start":
        raise ProtocolError("bad_key", f"{key!r} is not {PREFIX}/<user>/@start")
    return check_name("user", parts[2])


def robot_key(user: str, session: str, verb: str) -> str:
    if verb not in ROBOT_VERBS:
        raise ValueError(f"unknown robot verb {verb!r}")
    return f"{PREFIX}/@robot/{user}/{session}/{verb}"


def parse_robot_key(key: str) -> tuple[str, str, str]:
    parts = str(key).split("/")
    if len(parts) != 6 or parts[2] != "@robot" or parts[5] not in ROBOT_VERBS:
        raise ProtocolError("bad_key", f"{key!r} is not {PREFIX}/@robot/<user>/<session>/<verb>")
    return check_name("user", parts[3]), check_name("session", parts[4]), parts[5]


def stats_key(service: str) -> str:
    return f"{PREFIX}/@{service}/stats"


def alive_key(service: str, instance: str) -> str:
    return f"{ALIVE}/{service}/{instance}"
