"""What every service shares: a Zenoh session, a liveliness token, counters, a stats
queryable, and refusing bad messages the same way (error key, counter, log line)."""

from __future__ import annotations

import logging
import os
import socket
import threading
import time
from collections import Counter

import zenoh

from protocols import keys
from protocols.messages import ERROR
from protocols.schema import ProtocolError, dumps

log = logging.getLogger("assist.node")
LOG_EVERY_S = 1.0  # at most one log line per second per (session, code): a flood stays readable


def instance_name() -> str:
    return f"{socket.gethostname()}-{os.getpid()}"


class ServiceNode:
    """A named service on a Zenoh session. Close it (or use `with`) so no callback thread
    outlives the interpreter."""

    def __init__(self, service: str, config: zenoh.Config):
        self.service = service
        self.instance = instance_name()
        self.session = zenoh.open(config)
        self.counters: Counter[str] = Counter()
        self._logged: dict[tuple[str, str], float] = {}
        self._lock = threading.Lock()
        self.started = time.time()
        self._stats = self.session.declare_queryable(keys.stats_key(service), self._on_stats)
        self._token = None

    def announce(self) -> None:
        """Declare the liveliness token: call it last, once every key is being served, so
        whoever sees the token can use the service at once."""
        self._token = self.session.liveliness().declare_token(
            keys.alive_key(self.service, self.instance)
        )

    def count(self, name: str, n: int = 1) -> None:
        with self._lock:
            self.counters[name] += n

    def stats(self) -> dict:
        """The stats reply's body; services add their own figures."""
        with self._lock:
            counters = dict(self.counters)
        return {
            "service": self.service,
            "instance": self.instance,
            "uptime_s": time.time() - self.started,
            "counters": counters,
        }

    def _on_stats(self, query: zenoh.Query) -> None:
        with query:
            query.reply(query.key_expr, dumps(self.stats()))

    def refuse(self, error: ProtocolError, key: str, user: str | None, session: str | None):
        """Drop a message: publish the error where its sender listens, count it, log it."""
        self.count(f"refused.{error.code}")
        total = self.counters[f"refused.{error.code}"]
        if user and session and "/" not in user + session and not (user + session).count("*"):
            error_key = f"{keys.PREFIX}/{user}/{session}/error"
            try:
                self.session.put(
                    error_key,
                    ERROR.dump(
                        service=self.service,
                        code=error.code,
                        message=error.message,
                        key=str(key),
                        count=total,
                    ),
                )
            except zenoh.ZError:
                log.debug("could not publish error on %s", error_key)
        now = time.monotonic()
        tag = (f"{user}/{session}", error.code)
        if now - self._logged.get(tag, -1e9) >= LOG_EVERY_S:
            self._logged[tag] = now
            log.warning(
                "service=%s user=%s session=%s refused %s on %s: %s (total %d)",
                self.service,
                user,
                session,
                error.code,
                key,
                error.message,
                total,
            )

    def close(self) -> None:
        try:
            if self._token is not None:
                self._token.undeclare()
            self._stats.undeclare()
        finally:
            self.session.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def split_key(key: str) -> tuple[str | None, str | None]:
    """Best-effort (user, session) chunks of a session key, to send an error back even when
    the key itself is what is wrong."""
    parts = str(key).split("/")
    if len(parts) >= 5 and "/".join(parts[:2]) == keys.PREFIX:
        return parts[2], parts[3]
    return None, None


def reply_error(query: zenoh.Query, error: ProtocolError, service: str) -> None:
    query.reply_err(
        ERROR.dump(
            service=service,
            code=error.code,
            message=error.message,
            key=str(query.key_expr),
            count=1,
        )
    )
