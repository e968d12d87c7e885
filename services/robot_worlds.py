"""The robot service's worlds as the assist service asks for them: open one for a session
(or reopen it where the arm was), reset it for the next episode, close it; and which robot
services are alive (their liveliness tokens), so that no query is asked of none.
"""

from __future__ import annotations

import zenoh

from protocols import keys
from protocols.messages import (
    ROBOT_ADOPT,
    ROBOT_OPEN,
    ROBOT_OPENED,
    ROBOT_RESET,
    ROBOT_STATE,
    STATS,
    SessionOptions,
)
from protocols.schema import ProtocolError, Schema
from services.bus import query

ROBOT_TIMEOUT_S = 20.0  # opening a hard scene checks every grasp: allow for a slow machine


class RobotWorlds:
    """Queries to `@robot/<user>/<session>/open|reset|close`; `owner` is the asking service's
    instance, so the robot frees its worlds when that service goes."""

    def __init__(self, zsession: zenoh.Session, owner: str):
        self.zenoh = zsession
        self.owner = owner
        self.alive: set[str] = set()  # the robot services' liveliness keys

    def seen(self, sample: zenoh.Sample) -> bool:
        """Follow a robot's liveliness token: True where this sample changed whether any
        robot is alive (the last went, or the first came)."""
        before = bool(self.alive)
        if sample.kind == zenoh.SampleKind.DELETE:
            self.alive.discard(str(sample.key_expr))
        else:
            self.alive.add(str(sample.key_expr))
        return before != bool(self.alive)

    def open(self, user: str, session: str, options: SessionOptions, **resume) -> dict:
        """Open the session's world (`episode`, `resume`: where it was)."""
        body = ROBOT_OPEN.dump(
            seed=options.seed,
            difficulty=options.difficulty,
            clock=options.clock,
            min_goals=options.min_goals,
            owner=self.owner,
            **resume,
        )
        return self._ask(user, session, "open", body, ROBOT_OPENED)

    def adopt(self, user: str, session: str) -> dict:
        """Take over the world of a session whose owner went, as it is now."""
        return self._ask(user, session, "adopt", ROBOT_ADOPT.dump(owner=self.owner), ROBOT_OPENED)

    def reset(self, user: str, session: str, episode: int) -> dict:
        """The world back at its start for `episode`: the robot's first state."""
        return self._ask(user, session, "reset", ROBOT_RESET.dump(episode=episode), ROBOT_STATE)

    def close(self, user: str, session: str) -> None:
        """Free the session's world."""
        self._ask(user, session, "close", b"", STATS)

    def _ask(self, user: str, session: str, verb: str, body: bytes, schema: Schema) -> dict:
        if not self.alive:
            raise ProtocolError("unavailable", "the robot service is not alive")
        try:
            return query(
                self.zenoh, keys.robot_key(user, session, verb), body, schema, ROBOT_TIMEOUT_S
            )
        except ProtocolError as error:
            raise ProtocolError(error.code, f"robot: {error.message}") from None
