"""The key space, all under `assist/v1` (who publishes -> who listens). Every key expression
the project uses is built and parsed here, and nowhere else.

    <user>/@start                    queryable  start a session         (assist)
    <user>/<session>/input           put        user twist + gripper    (client -> assist)
    <user>/<session>/command         put        blended command         (assist -> robot)
    <user>/<session>/state           put        joint + hand state      (robot -> all)
    <user>/<session>/belief          put        posterior, alpha        (assist -> user)
    <user>/<session>/demo            put        a finished episode      (assist -> learners)
    <user>/<session>/record          put        the session's record    (assist -> store)
    <user>/<session>/error           put        refused messages        (services -> sender)
    <user>/<session>/episode         queryable  start the next episode  (assist)
    <user>/<session>/end             queryable  end the session         (assist)
    <user>/<session>/scene           queryable  goals, grasps, obstacles (robot)
    <user>/<session>/guessing        queryable  start a guessing session (legibility)
    <user>/<session>/guess           queryable  answer a snippet, get the next (legibility)
    <user>/<session>/stop            queryable  end a guessing session early (legibility)
    <user>/<session>/feedback        put        an episode's feedback    (goal-learner -> user)
    <user>/feedback/history          queryable  a user's feedback so far (goal-learner)
    <user>/feedback/record           queryable  the predictor's record with the user (goal-learner)
    <user>/model/current|history     queryable  the user's learned model (goal-learner)
    <user>/model/updated             put        a new model version      (goal-learner)
    <user>/model/observer/current|history  queryable  how the user reads motion (legibility)
    @robot/<user>/<session>/<verb>   queryable  open|adopt|reset|close|stats  (robot, for assist)
    @owner/<user>/<instance>         liveliness the assist instance that owns a user's sessions
    @handover/<user>/<session>       put        what another instance needs to take a session
    @learner/<user>/<session>/demo   queryable  deliver a demo; ack once stored (goal-learner)
    @lease/<user>/<session>          liveliness a session's client is alive  (client)
    @<service>/stats                 queryable  a service's counters
    @alive/<service>/<instance>      liveliness tokens
    @bench/<name>                    put        a benchmark's own traffic (bare round trips)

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
    "record",
    "error",
    "episode",
    "end",
    "scene",
    "guessing",
    "guess",
    "stop",
    "feedback",
)
ROBOT_VERBS = ("open", "adopt", "reset", "close", "stats")
MODEL_QUERIES = ("current", "history")
RESERVED_SESSIONS = ("model", "feedback")  # <user>/model/**, <user>/feedback/**: the learner's
NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$")
ALIVE = f"{PREFIX}/@alive"
START_ALL = f"{PREFIX}/*/@start"


def check_name(kind: str, name: str) -> str:
    """User and session names: 1-64 of letters, digits, `_ . -`, not starting with `@`."""
    if not isinstance(name, str) or not NAME.match(name):
        raise ProtocolError(
            "bad_key", f"{kind} {name!r} must be 1-64 letters, digits, '_', '.' or '-'"
        )
    if kind == "session" and name in RESERVED_SESSIONS:
        raise ProtocolError("bad_key", f"session name {name!r} is reserved")
    return name


def _chunks(key: str) -> list[str]:
    return str(key).split("/")


# --- sessions ---------------------------------------------------------------------------------


def session_key(user: str, session: str, topic: str) -> str:
    if topic not in SESSION_TOPICS:
        raise ValueError(f"unknown session topic {topic!r}")
    return f"{PREFIX}/{user}/{session}/{topic}"


def session_keys(user: str, session: str) -> dict[str, str]:
    return {topic: session_key(user, session, topic) for topic in SESSION_TOPICS}


def every_session(topic: str, users: str = "*") -> str:
    """One topic of every session (of the users a key chunk such as `*` or `a$*` matches)."""
    if topic not in SESSION_TOPICS:
        raise ValueError(f"unknown session topic {topic!r}")
    return f"{PREFIX}/{users}/*/{topic}"


def user_chunk(key: str) -> str:
    """The user's chunk of a session or start key, unchecked (which instance answers for
    it is decided on it, services/owners.py; the owner checks it)."""
    parts = _chunks(key)
    return parts[2] if len(parts) > 2 else ""


def parse_session_key(key: str) -> tuple[str, str, str]:
    """(user, session, topic) of a session key; ProtocolError("bad_key") otherwise."""
    parts = _chunks(key)
    if len(parts) != 5 or "/".join(parts[:2]) != PREFIX or parts[4] not in SESSION_TOPICS:
        raise ProtocolError("bad_key", f"{key!r} is not {PREFIX}/<user>/<session>/<topic>")
    return check_name("user", parts[2]), check_name("session", parts[3]), parts[4]


def sender_of(key: str) -> tuple[str | None, str | None]:
    """Best-effort (user, session) of a session key, to tell a sender what was wrong even
    when the key itself is (None where no valid names can be read from it)."""
    parts = _chunks(key)
    if len(parts) < 5 or "/".join(parts[:2]) != PREFIX:
        return None, None
    try:
        return check_name("user", parts[2]), check_name("session", parts[3])
    except ProtocolError:
        return None, None


def start_key(user: str) -> str:
    return f"{PREFIX}/{user}/@start"


def parse_start_key(key: str) -> str:
    parts = _chunks(key)
    if len(parts) != 4 or "/".join(parts[:2]) != PREFIX or parts[3] != "@start":
        raise ProtocolError("bad_key", f"{key!r} is not {PREFIX}/<user>/@start")
    return check_name("user", parts[2])


# --- models -----------------------------------------------------------------------------------


def model_key(user: str, what: str) -> str:
    if what not in (*MODEL_QUERIES, "updated"):
        raise ValueError(f"unknown model key {what!r}")
    return f"{PREFIX}/{user}/model/{what}"


EVERY_MODEL_QUERY = f"{PREFIX}/*/model/*"
EVERY_OBSERVER_MODEL_QUERY = f"{PREFIX}/*/model/observer/*"


def observer_model_key(user: str, what: str) -> str:
    """The legibility service's model of how a user reads the robot's motion."""
    if what not in MODEL_QUERIES:
        raise ValueError(f"unknown model key {what!r}")
    return f"{PREFIX}/{user}/model/observer/{what}"


def parse_observer_model_key(key: str) -> tuple[str, str]:
    parts = _chunks(key)
    if len(parts) != 6 or parts[3:5] != ["model", "observer"] or parts[5] not in MODEL_QUERIES:
        raise ProtocolError(
            "bad_key", f"{key!r} is not {PREFIX}/<user>/model/observer/current|history"
        )
    return check_name("user", parts[2]), parts[5]


def parse_model_key(key: str) -> tuple[str, str]:
    parts = _chunks(key)
    if len(parts) != 5 or parts[3] != "model" or parts[4] not in MODEL_QUERIES:
        raise ProtocolError("bad_key", f"{key!r} is not {PREFIX}/<user>/model/current|history")
    return check_name("user", parts[2]), parts[4]


FEEDBACK_QUERIES = ("history", "record")


def feedback_key(user: str, what: str) -> str:
    """A user's feedback reports, oldest first (`history`), or the predictor's track record
    with them (`record`); the goal-learner answers."""
    if what not in FEEDBACK_QUERIES:
        raise ValueError(f"unknown feedback key {what!r}")
    return f"{PREFIX}/{user}/feedback/{what}"


EVERY_FEEDBACK_QUERY = f"{PREFIX}/*/feedback/*"


def parse_feedback_key(key: str) -> tuple[str, str]:
    parts = _chunks(key)
    if (
        len(parts) != 5
        or "/".join(parts[:2]) != PREFIX
        or parts[3] != "feedback"
        or parts[4] not in FEEDBACK_QUERIES
    ):
        raise ProtocolError("bad_key", f"{key!r} is not {PREFIX}/<user>/feedback/history|record")
    return check_name("user", parts[2]), parts[4]


# --- the robot's control keys -----------------------------------------------------------------


def robot_key(user: str, session: str, verb: str) -> str:
    if verb not in ROBOT_VERBS:
        raise ValueError(f"unknown robot verb {verb!r}")
    return f"{PREFIX}/@robot/{user}/{session}/{verb}"


def every_robot_key(users: str = "*") -> str:
    return f"{PREFIX}/@robot/{users}/*/*"


def parse_robot_key(key: str) -> tuple[str, str, str]:
    parts = _chunks(key)
    if len(parts) != 6 or parts[2] != "@robot" or parts[5] not in ROBOT_VERBS:
        raise ProtocolError("bad_key", f"{key!r} is not {PREFIX}/@robot/<user>/<session>/<verb>")
    return check_name("user", parts[3]), check_name("session", parts[4]), parts[5]


def control_sender(key: str) -> tuple[str | None, str | None]:
    """Best-effort (user, session) of a service's control key (@robot, @learner), as
    `sender_of`."""
    parts = _chunks(key)
    if len(parts) != 6 or parts[2] not in ("@robot", "@learner"):
        return None, None
    return sender_of("/".join([*parts[:2], *parts[3:]]))


# --- demo delivery and leases ----------------------------------------------------------------


def learner_demo_key(user: str, session: str) -> str:
    """Where the assist service delivers a session's demos to the goal-learner (a query,
    answered once the demo is stored)."""
    return f"{PREFIX}/@learner/{user}/{session}/demo"


EVERY_LEARNER_DEMO = f"{PREFIX}/@learner/*/*/demo"


def parse_learner_demo_key(key: str) -> tuple[str, str]:
    parts = _chunks(key)
    if len(parts) != 6 or "/".join(parts[:3]) != f"{PREFIX}/@learner" or parts[5] != "demo":
        raise ProtocolError("bad_key", f"{key!r} is not {PREFIX}/@learner/<user>/<session>/demo")
    return check_name("user", parts[3]), check_name("session", parts[4])


def lease_key(user: str, session: str) -> str:
    """A session client's liveliness token: the session lives while it does."""
    return f"{PREFIX}/@lease/{user}/{session}"


EVERY_LEASE = f"{PREFIX}/@lease/*/*"


def parse_lease_key(key: str) -> tuple[str, str]:
    return _user_and_session(key, "@lease")


def _user_and_session(key: str, chunk: str) -> tuple[str, str]:
    """(user, session) of a key `<PREFIX>/<chunk>/<user>/<session>`, else bad_key."""
    parts = _chunks(key)
    if len(parts) != 5 or "/".join(parts[:3]) != f"{PREFIX}/{chunk}":
        raise ProtocolError("bad_key", f"{key!r} is not {PREFIX}/{chunk}/<user>/<session>")
    return check_name("user", parts[3]), check_name("session", parts[4])


# --- which assist instance owns a user (services/owners.py) ------------------------------------


def owner_key(user: str, instance: str) -> str:
    """The liveliness token of the assist instance that owns `user`'s sessions."""
    return f"{PREFIX}/@owner/{user}/{instance}"


EVERY_OWNER = f"{PREFIX}/@owner/*/*"


def parse_owner_key(key: str) -> tuple[str, str]:
    """(user, instance) of an owner token's key."""
    parts = _chunks(key)
    if len(parts) != 5 or "/".join(parts[:3]) != f"{PREFIX}/@owner":
        raise ProtocolError("bad_key", f"{key!r} is not {PREFIX}/@owner/<user>/<instance>")
    return check_name("user", parts[3]), parts[4]


def handover_key(user: str, session: str) -> str:
    """A session's handover: what another assist instance needs to take it over."""
    return f"{PREFIX}/@handover/{user}/{session}"


EVERY_HANDOVER = f"{PREFIX}/@handover/*/*"


def parse_handover_key(key: str) -> tuple[str, str]:
    return _user_and_session(key, "@handover")


# --- services ---------------------------------------------------------------------------------


def stats_key(service: str) -> str:
    return f"{PREFIX}/@{service}/stats"


def alive_key(service: str, instance: str) -> str:
    return f"{ALIVE}/{service}/{instance}"


def every_alive(service: str = "*") -> str:
    """The liveliness tokens of every instance of a service (`*`: of every service)."""
    return f"{ALIVE}/{service}/*"


def parse_alive_key(key: str) -> tuple[str, str]:
    """(service, instance) of a liveliness token's key."""
    parts = _chunks(key)
    if len(parts) != 5 or "/".join(parts[:3]) != ALIVE:
        raise ProtocolError("bad_key", f"{key!r} is not {ALIVE}/<service>/<instance>")
    return parts[3], parts[4]


def bench_key(name: str) -> str:
    """A benchmark's own traffic (the bare round trip it compares the services with)."""
    return f"{PREFIX}/@bench/{name}"


# --- access control (the secure profile, services/access.py) ----------------------------------
# What a user's own client may do, by what it is: Zenoh's `**` never matches a chunk that
# starts with `@`, so each such key is named in full.
USER_PUTS = ("input",)  # per session: what the user's client sends
USER_QUERIES = ("episode", "end", "scene", "guessing", "guess", "stop")  # per session
USER_READS = ("state", "belief", "demo", "error", "feedback")  # per session, delivered to it


def user_access(user: str) -> dict[str, list[str]]:
    """The key expressions of `user`'s own that their client may put on, query, read
    (subscribe to and be delivered), hold a liveliness token on, and the services'
    liveliness it may watch (so it can wait for them)."""
    return _access(check_name("user", user))


def pages_access(services: list[str]) -> dict[str, list[str]]:
    """What the browser pages' server may do: every user's own keys, as each user may (it
    acts for the participant logged in on each page), and read the `services`' stats (the
    experimenter's page shows them)."""
    access = _access("*")
    access["query"] = [*access["query"], *(stats_key(s) for s in services)]
    return access


def _access(user: str) -> dict[str, list[str]]:
    return {
        "put": [session_key(user, "*", topic) for topic in USER_PUTS],
        "query": [
            start_key(user),
            *(session_key(user, "*", topic) for topic in USER_QUERIES),
            *(model_key(user, what) for what in MODEL_QUERIES),
            *(observer_model_key(user, what) for what in MODEL_QUERIES),
            *(feedback_key(user, what) for what in FEEDBACK_QUERIES),
        ],
        "read": [
            *(session_key(user, "*", topic) for topic in USER_READS),
            model_key(user, "updated"),
        ],
        "lease": [lease_key(user, "*")],
        # the services' subscriptions to every user's puts, made known to the user's
        # publishers (a client's publisher sends only where a subscriber is declared)
        "heard": [every_session(topic) for topic in USER_PUTS],
        "watch": [every_alive()],
    }


def service_access(services: list[str]) -> list[str]:
    """Every key expression the services use among themselves and with every user."""
    return [
        f"{PREFIX}/**",
        START_ALL,
        every_robot_key(),
        EVERY_LEARNER_DEMO,
        EVERY_LEASE,
        EVERY_OWNER,
        EVERY_HANDOVER,
        every_alive(),
        *(stats_key(service) for service in services),
        bench_key("**"),
    ]
