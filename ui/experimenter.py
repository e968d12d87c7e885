"""The experimenter's requests to `assist ui`: set up a participant's session, see who is
alive (what `assist status` shows), and read one participant's stored history (what
`assist models` and `assist feedback` show), all through the services' own queries."""

from __future__ import annotations

import json

from protocols import keys
from protocols.messages import FEEDBACK_HISTORY, MODEL_HISTORY, STATS
from protocols.schema import ProtocolError
from protocols.ui import ASSIGN, EXPERIMENTER_MESSAGES, HISTORY, checked
from services.bus import alive_services, query

STATS_TIMEOUT_S = 2.0


def handle(server, body) -> dict:
    """One request of an experimenter's page; raises ProtocolError for what is refused."""
    schema, message = checked(body, EXPERIMENTER_MESSAGES, "an experimenter")
    if schema is ASSIGN:
        return assign(server, message)
    if schema is HISTORY:
        return history(server.zenoh, keys.check_name("user", message["user"]))
    return status(server)


def assign(server, message: dict) -> dict:
    """Keep the participant's next session and tell their open pages."""
    user = keys.check_name("user", message["user"])
    assignment = {k: v for k, v in message.items() if k != "schema" and v is not None}
    server.assignments[user] = assignment
    for page in list(server.pages):
        if page.user == user:
            page.emit("assignment", json.dumps(assignment))
    return {"assigned": assignment, "pages": sum(p.user == user for p in server.pages)}


def status(server) -> dict:
    """The services alive and each one's stats, and the participants' pages open here."""
    alive = alive_services(server.zenoh, timeout=1.0)
    services = {}
    for name, instances in sorted(alive.items()):
        try:
            stats = query(server.zenoh, keys.stats_key(name), b"", STATS, STATS_TIMEOUT_S)
        except ProtocolError as error:
            stats = {"error": error.message}
        services[name] = {"instances": instances, "stats": stats}
    pages = sorted(
        {"user": p.user, "session": p.drive.session if p.drive else None}.items()
        for p in server.pages
        if p.role == "participant"
    )
    return {"services": services, "pages": [dict(p) for p in pages]}


def history(zsession, user: str) -> dict:
    """The user's model versions (goal weights and observer) and feedback reports; what is
    not stored yet comes back empty, not as an error."""
    out: dict = {"user": user}
    lookups = {
        "models": (keys.model_key(user, "history"), MODEL_HISTORY),
        "observer_models": (keys.observer_model_key(user, "history"), MODEL_HISTORY),
        "feedback": (keys.feedback_key(user, "history"), FEEDBACK_HISTORY),
    }
    for name, (key, schema) in lookups.items():
        try:
            reply = query(zsession, key, b"", schema, STATS_TIMEOUT_S)
        except ProtocolError as error:
            if error.code not in ("unknown_user", "unavailable"):
                raise
            out[name] = []
            continue
        out[name] = reply["reports"] if name == "feedback" else reply["models"]
    return out
