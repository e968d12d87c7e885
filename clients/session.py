"""A client of the services, as any program (a person's UI, a simulated user, a benchmark)
uses them: start a session, send inputs, watch state and belief, run episodes, end."""

from __future__ import annotations

import dataclasses
import secrets
import time

import zenoh

from protocols import keys
from protocols.messages import (
    EPISODE_START,
    EPISODE_STARTED,
    INPUT,
    MODEL,
    SESSION_END,
    SESSION_ENDED,
    SESSION_STARTED,
    SessionOptions,
)
from protocols.schema import ProtocolError
from protocols.teleop import UserInput
from services.bus import alive_services, query
from services.registry import SESSION_SERVICES


def wait_for_services(
    zsession: zenoh.Session, timeout: float = 10.0, names: tuple[str, ...] = SESSION_SERVICES
) -> None:
    """Until every service named (by default those a session needs) answers liveliness: a
    service declares its token last, so a query sent once it is seen finds its keys (one
    sent sooner, from a session just opened, may find no route and get no answer)."""
    deadline = time.monotonic() + timeout
    while True:
        alive = alive_services(zsession, timeout=0.5)
        if all(name in alive for name in names):
            return
        if time.monotonic() > deadline:
            missing = [n for n in names if n not in alive]
            raise ProtocolError("unavailable", f"services not alive: {', '.join(missing)}")
        time.sleep(0.1)


class SessionClient:
    """One running session of one user.

    The client names its session and subscribes to the session's topics *before* asking
    for it, so that the robot's first state after the first input cannot be lost (a put
    right after a remote subscriber appears may be dropped; see docs/protocol.md). It holds
    the session's lease (a liveliness token) from then until close(): when this process
    goes, the session ends, its demo saved. Inputs carry a sequence number and queries the
    last one sent, so the service handles them in the order they were sent.
    """

    def __init__(self, zsession: zenoh.Session, user: str, name: str | None = None):
        self.zenoh = zsession
        self.user = keys.check_name("user", user)
        self.session = keys.check_name("session", secrets.token_hex(16) if name is None else name)
        self.keys = keys.session_keys(self.user, self.session)
        self.started: dict = {}
        self.episode = 0
        self._subscribers: list = []
        self._input = zsession.declare_publisher(
            self.keys["input"], express=True, congestion_control=zenoh.CongestionControl.BLOCK
        )
        self._lease = zsession.liveliness().declare_token(keys.lease_key(self.user, self.session))
        self._sent = 0  # inputs sent: the next one's seq
        self._closed = False

    @classmethod
    def start(
        cls,
        zsession: zenoh.Session,
        user: str,
        options: SessionOptions | None = None,
        subscriptions: dict | None = None,
    ) -> SessionClient:
        """Start a session; `subscriptions` maps topics (state, belief, demo, error) to
        callbacks taking the payload bytes, declared before the session starts."""
        options = options or SessionOptions()
        client = cls(zsession, user, options.session)
        try:
            for topic, callback in (subscriptions or {}).items():
                client.subscribe(topic, callback)
            body = dataclasses.replace(options, session=client.session).message()
            client.started = query(zsession, keys.start_key(user), body, SESSION_STARTED)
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

    def send(self, command: UserInput, tick: int | None = None, sent_ns: int | None = None):
        """One input (`tick`: the state it answers, on the simulated clock)."""
        self._input.put(command.message(tick, sent_ns, self._sent))
        self._sent += 1

    def send_message(self, fields: dict) -> None:
        """One input given as the fields of an `assist.input/1` already checked (a page's),
        numbered as `send` numbers its own."""
        self._input.put(INPUT.dump(**{**fields, "seq": self._sent}))
        self._sent += 1

    def _after(self) -> dict:
        """A query's `after`: the seq of the last input sent before it."""
        return {"after": self._sent - 1} if self._sent else {}

    def next_episode(self, arbitration: str | None = None, trial: dict | None = None) -> dict:
        """The next episode (under `arbitration`, the session's when None; a study's `trial`:
        its target, and the robot made wrong, protocols/messages.py TRIAL)."""
        body = self._after()
        if arbitration is not None:
            body["arbitration"] = arbitration
        if trial is not None:
            body["trial"] = trial
        reply = query(self.zenoh, self.keys["episode"], EPISODE_START.dump(**body), EPISODE_STARTED)
        self.episode = reply["episode"]
        return reply

    def end(self) -> dict:
        """End the session. The assist service has the running episode's demo in its outbox
        and published before it answers; close() this client once you have the answer."""
        return query(self.zenoh, self.keys["end"], SESSION_END.dump(**self._after()), SESSION_ENDED)

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        for subscriber in self._subscribers:
            subscriber.undeclare()
        self._subscribers.clear()
        self._input.undeclare()
        self._lease.undeclare()


def query_model(zsession: zenoh.Session, user: str, timeout: float = 2.0) -> dict:
    """A user's current learned model from the goal-learner service."""
    return query(zsession, keys.model_key(user, "current"), b"", MODEL, timeout=timeout)
