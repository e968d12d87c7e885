"""Which assist instance owns which user, when several serve the same users
(`assist bench load --instances 2`, docs/architecture.md).

Each user has exactly one owner at a time: the instance whose owner token
(`@owner/<user>/<instance>`, Zenoh liveliness) is alive, or, for a user without one, the
instance that rendezvous hashing picks among the live instances (`@alive/assist/*`), which
every instance computes alike. Every instance hears every start, input and query of every
user; the owner alone acts on them, and the others drop them unanswered, so exactly one
replies. An owner publishes each of its sessions on `@handover/<user>/<session>`. When its
liveliness goes, the hash picks, among the others, the heir of each of its users, which
takes their sessions over (services/assist.py `_adopt`).

Two instances can claim one user at once only while their views of who is alive differ
(one has just started, and the other has not yet seen it): the lower-named claim wins.
"""

from __future__ import annotations

import hashlib
import threading
from collections.abc import Callable

import zenoh

from protocols import keys
from protocols.schema import ProtocolError


def _rank(instance: str, user: str) -> bytes:
    return hashlib.blake2b(f"{instance}\0{user}".encode(), digest_size=8).digest()


class Owners:
    """This instance's view of the service's live instances and of who owns each user;
    `on_gone(instance)` is called (on a Zenoh thread) when another instance's liveliness
    goes."""

    def __init__(
        self,
        zsession: zenoh.Session,
        service: str,
        instance: str,
        on_gone: Callable[[str], None],
    ):
        self.instance = instance
        self.instances = {instance}
        self.claims: dict[str, set[str]] = {}  # user -> the instances whose token is alive
        self._tokens: dict[str, zenoh.LivelinessToken] = {}
        self._on_gone = on_gone
        self._lock = threading.Lock()
        self._liveliness = zsession.liveliness()
        self._subs = [
            self._liveliness.declare_subscriber(
                keys.every_alive(service), self._on_alive, history=True
            ),
            self._liveliness.declare_subscriber(keys.EVERY_OWNER, self._on_claim, history=True),
        ]

    def owner_of(self, user: str) -> str:
        """The instance that acts for `user` now."""
        with self._lock:
            holders = self.claims.get(user, set()) & self.instances
            if holders:
                return min(holders)
            return max(self.instances, key=lambda instance: _rank(instance, user))

    def mine(self, user: str) -> bool:
        return self.owner_of(user) == self.instance

    def claim(self, user: str) -> None:
        """Own `user` (a token others see) until released."""
        with self._lock:
            if user in self._tokens:
                return
            self._tokens[user] = self._liveliness.declare_token(keys.owner_key(user, self.instance))
            self.claims.setdefault(user, set()).add(self.instance)

    def release(self, user: str) -> None:
        with self._lock:
            token = self._tokens.pop(user, None)
            holders = self.claims.get(user)
            if holders is not None:
                holders.discard(self.instance)
                if not holders:
                    del self.claims[user]
        if token is not None:
            token.undeclare()

    def owned(self) -> int:
        with self._lock:
            return len(self._tokens)

    def _on_alive(self, sample: zenoh.Sample) -> None:
        try:
            _, instance = keys.parse_alive_key(str(sample.key_expr))
        except ProtocolError:
            return
        if instance == self.instance:
            return
        gone = sample.kind == zenoh.SampleKind.DELETE
        with self._lock:
            if gone:
                self.instances.discard(instance)
            else:
                self.instances.add(instance)
        if gone:
            self._on_gone(instance)

    def _on_claim(self, sample: zenoh.Sample) -> None:
        try:
            user, instance = keys.parse_owner_key(str(sample.key_expr))
        except ProtocolError:
            return
        with self._lock:
            holders = self.claims.setdefault(user, set())
            if sample.kind == zenoh.SampleKind.DELETE:
                holders.discard(instance)
                if not holders:
                    del self.claims[user]
            else:
                holders.add(instance)

    def close(self) -> None:
        for sub in self._subs:
            sub.undeclare()
        with self._lock:
            tokens, self._tokens = list(self._tokens.values()), {}
        for token in tokens:
            token.undeclare()
