"""The browser page's messages to and from `assist ui`, over its websocket (docs/ui.md).

A page speaks the wire protocol's own messages (docs/protocol.md), wrapped: a request names
the page's count `id` and carries one wire message as `body`; the server answers a query
with a reply of that id and relays the session's topics as events. Which user's keys a page
reaches is fixed once, by its hello: nothing in a later message can name another user.
"""

from __future__ import annotations

from protocols.messages import (
    CAMERA,
    EPISODE_START,
    GUESS,
    GUESSING_START,
    INPUT,
    MAX_GUESS_QUERIES,
    POLICIES,
    SCENE_KINDS,
    SESSION_END,
    SESSION_START,
)
from protocols.schema import Field, ProtocolError, Schema

MAX_FRAME_BYTES = 64 * 1024  # a page's frame larger than this is refused, not parsed
ROLES = ("participant", "experimenter")

# the wire messages a participant's page may send, by schema id
PAGE_MESSAGES = {
    schema.id: schema
    for schema in (INPUT, SESSION_START, EPISODE_START, SESSION_END, GUESSING_START, GUESS)
}

# every session's view unless the experimenter chose another: facing the robot across the
# table, from above, so the whole arm and every object are in sight
DEFAULT_CAMERA = {"position": [1.8, 0.0, 1.0], "target": [0.3, 0.0, 0.28], "fov": 45.0}

HELLO = Schema(
    "ui.hello",
    1,
    {
        "role": Field("str", choices=ROLES),
        "user": Field("str", required=False),  # a participant's: every key the page reaches
        # under the secure profile: the user's password (the experimenter's page: the
        # `experimenter` user's), checked against the users file; never stored or logged
        "password": Field("str", required=False),
    },
)
REQUEST = Schema(
    "ui.request",
    1,
    {
        "id": Field("int", low=0),  # the page's count of its requests: the reply names it
        "body": Field("any"),  # one wire message (PAGE_MESSAGES), or an experimenter's ui.*
    },
)
REPLY = Schema(
    "ui.reply",
    1,
    {
        "id": Field("int", low=0),
        "ok": Field("bool"),
        "body": Field("any"),  # the wire reply, or an assist.error/1 body when not ok
    },
)
EVENT = Schema(
    "ui.event",
    1,
    {
        # state, belief, demo (its summary), feedback, error: the session's topics; welcome:
        # the answer to hello
        "topic": Field("str"),
        "body": Field("any"),
    },
)

# --- a study's participant (their page's requests in a study, docs/study.md) ----------------

STUDY_CONSENT = Schema("ui.study.consent", 1, {})  # they agree to the consent screen's text
STUDY_NEXT = Schema("ui.study.next", 1, {})  # start the next trial of their schedule
STUDY_ANSWER = Schema(  # one questionnaire's answers after a block
    "ui.study.answer",
    1,
    {"instrument": Field("str"), "answer": Field("object", item=Schema("answer", 0, strict=False))},
)
STUDY_MESSAGES = {schema.id: schema for schema in (STUDY_CONSENT, STUDY_NEXT, STUDY_ANSWER)}

# --- the experimenter's requests (their `body`) ---------------------------------------------

ASSIGN = Schema(  # set up a participant's next session; their page starts it
    "ui.assign",
    1,
    {
        "user": Field("str"),
        "task": Field("str", required=False, default="drive", choices=("drive", "guess")),
        "seed": Field("int", required=False, default=0, low=0),
        "difficulty": Field("str", required=False, default="easy", choices=SCENE_KINDS),
        "arbitration": Field("str", required=False, default="timid"),
        "policy": Field("str", required=False, default="straight", choices=POLICIES),
        "episodes": Field("int", required=False, default=5, low=1, high=200),
        "queries": Field("int", required=False, default=30, low=1, high=MAX_GUESS_QUERIES),
        "press": Field("bool", required=False, default=False),
        "camera": Field("object", item=CAMERA, required=False),
    },
)
STATUS = Schema("ui.status", 1, {})  # the services alive, their stats, the pages open
HISTORY = Schema("ui.history", 1, {"user": Field("str")})  # a user's models and feedback
SCORES = Schema(  # what `assist eval` scores for one user, read from the store
    "ui.scores",
    1,
    {
        "user": Field("str"),
        "kind": Field("str", required=False, default="goal", choices=("goal", "observer")),
    },
)
STUDY_ENROL = Schema("ui.study.enrol", 1, {})  # a new participant of the server's study
STUDY_PARTICIPANTS = Schema("ui.study.participants", 1, {})  # each, and where they are
EXPERIMENTER_MESSAGES = {
    schema.id: schema
    for schema in (ASSIGN, STATUS, HISTORY, SCORES, STUDY_ENROL, STUDY_PARTICIPANTS)
}


def checked(body, allowed: dict[str, Schema], who: str) -> tuple[Schema, dict]:
    """A request's body as one of the `allowed` messages (by schema id) and its checked
    fields; ProtocolError naming what `who` may send otherwise."""
    if not isinstance(body, dict):
        raise ProtocolError("malformed_json", "a request's body is a JSON object")
    schema = allowed.get(body.get("schema"))
    if schema is None:
        raise ProtocolError("wrong_schema", f"{who} sends one of {', '.join(allowed)}")
    return schema, schema.validate(body)
