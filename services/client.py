"""A client of the services, as any program (a person's UI, a simulated user, a benchmark)
uses them: start a session, send inputs, watch state and belief, run episodes, end."""

from __future__ import annotations

import secrets
import time

import zenoh

from protocols import keys
from protocols.messages import (
    EPISODE_START,
    EPISODE_STARTED,
    INPUT,
    SESSION_END,
    SESSION_ENDED,
    SESSION_START,
    SESSION_STARTED,
)
from protocols.schema import ProtocolError, Schema, loads

QUERY_TIMEOUT_S = 30.0


def query(
    session: zenoh.Session, key: str, payload: bytes, schema: Schema, timeout=QUERY_TIMEOUT_S
):
    """One answer to a query, validated; a reply_err comes back as its ProtocolError."""
    for reply in session.get(key, payload=payload, timeout=timeout):
        if reply.ok is not None:
            return schema.parse(reply.ok.payload.to_bytes())
        error = loads(reply.err.payload.to_bytes())
        if isinstance(error, dict) and error.get("code"):
            raise ProtocolError(error["code"], error.get("message", ""))
        raise ProtocolError("internal", f"error reply: {error!r}")
    raise ProtocolError("unavailable", f"no answer on {key} within {timeout:.0f} s")


def wait_for_services(session: zenoh.Session, timeout: float = 10.0) -> None:
    """Until the assist service's start queryable answers liveliness (robot too)."""
    from services.up import ASSISTANCE, alive_services

    deadline = time.monotonic() + timeout
    while True:
        alive = alive_services(session, timeout=0.5)
        if all(name in alive for name in ASSISTANCE):
            return
        if time.monotonic() > deadline:
            missing = [n for n in ASSISTANCE if n not in alive]
            raise ProtocolError("unavailable", f"services not alive: {missing}")
        time.sleep(0.1)


class SessionClient:
    """One running session of one user.

    The client names its session and subscribes to the session's topics *before* asking
    for it, so that the robot's first state after the first input cannot be lost (a put
    right after a remote subscriber appears may be dropped; see docs/protocol.md).
    """

    def __init__(self, session: zenoh.Session, user: str, name: str | None = None):
        self.zenoh = session
        self.user = keys.check_name("user", user)
        self.session = keys.check_name("session", name or secrets.token_hex(4))
        self.keys = keys.session_keys(self.user, self.session)
        self.started: dict = {}
        self.episode = 0
        self._subscribers: list = []
        self._input = session.declare_publisher(
            self.keys["input"], express=True, congestion_control=zenoh.CongestionControl.BLOCK
        )
        self._closed = False

    @classmethod
    def start(
        cls,
        session: zenoh.Session,
        user: str,
        seed: int = 0,
        difficulty: str = "easy",
        arbitration: str = "timid",
        clock: str = "real",
        name: str | None = None,
        subscriptions: dict | None = None,
        prediction: str = "straight",
    ) -> SessionClient:
        """Start a session; `subscriptions` maps topics (state, belief, demo, error) to
        callbacks taking the payload bytes, declared before the session starts."""
        client = cls(session, user, name)
        try:
            for topic, callback in (subscriptions or {}).items():
                client.subscribe(topic, callback)
            body = {
                "session": client.session,
                "seed": seed,
                "difficulty": difficulty,
                "arbitration": arbitration,
                "clock": clock,
                "prediction": prediction,
            }
            client.started = query(
                session, keys.start_key(user), SESSION_START.dump(**body), SESSION_STARTED
            )
        except BaseException:
            client.close()
            raise
        return client

    def subscribe(self, topic: str, callback) -> None:
        """`callback(payload_bytes)` for every message on one of the session's topics."""
        self._subscribers.append(
            self.zenoh.declare_subscriber(
                self.keys[topic], lambda sample: callback(sample.payload.to_bytes())
            )
        )

    def send(self, linear, angular=(0.0, 0.0, 0.0), close=False, tick=None, sent_ns=None):
        body = {"linear": list(linear), "angular": list(angular), "close": close}
        if tick is not None:
            body["tick"] = tick
        if sent_ns is not None:
            body["sent_ns"] = sent_ns
        self._input.put(INPUT.dump(**body))

    def next_episode(self, arbitration: str | None = None) -> dict:
        body = {} if arbitration is None else {"arbitration": arbitration}
        reply = query(self.zenoh, self.keys["episode"], EPISODE_START.dump(**body), EPISODE_STARTED)
        self.episode = reply["episode"]
        return reply

    def end(self) -> dict:
        """End the session (its last demo is published before the answer is sent; close()
        this client once you have it)."""
        return query(self.zenoh, self.keys["end"], SESSION_END.dump(), SESSION_ENDED)

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        for subscriber in self._subscribers:
            subscriber.undeclare()
        self._subscribers.clear()
        self._input.undeclare()


def query_model(session: zenoh.Session, user: str, timeout: float = 2.0) -> dict:
    """A user's current learned model from the goal-learner service."""
    from protocols.messages import MODEL

    return query(session, keys.model_key(user, "current"), b"", MODEL, timeout=timeout)
