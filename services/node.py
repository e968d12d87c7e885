"""What every service shares: a Zenoh session, a liveliness token, counters, a stats
queryable, refusing bad messages the same way (error key, counter, log line), and guards
that keep any failure inside a callback from escaping into Zenoh's threads."""

from __future__ import annotations

import logging
import os
import socket
import threading
import time
from collections import Counter
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor

import zenoh

from protocols import keys
from protocols.messages import ERROR
from protocols.schema import ProtocolError, dumps

log = logging.getLogger("assist.node")
LOG_EVERY_S = 1.0  # at most one log line per second per (session, code): a flood stays readable
MAX_LOG_TAGS = 10_000  # the rate limiter forgets its oldest senders beyond this many
# error messages per (session, code): a burst of ERROR_BURST, then ERROR_RATE a second (a
# token bucket): a flood's sender learns each kind of refusal, with its running `count`,
# without the service spending itself on telling it
ERROR_BURST = 50
ERROR_RATE = 20.0
CLOSE_WAIT_S = 1.0  # a closing service waits this long for work in flight, then closes anyway


def instance_name() -> str:
    return f"{socket.gethostname()}-{os.getpid()}"


def resident_mb(pid: int | None = None) -> float:
    """A process's resident memory (this one's by default), MB; 0 where it cannot be read."""
    import os
    from pathlib import Path

    try:
        status = Path(f"/proc/{pid or os.getpid()}/status").read_text()
    except OSError:
        return 0.0
    for line in status.splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return 0.0


def shown(text: object, limit: int = 200) -> str:
    """Untrusted text (a key, a name) as it may go into a log line: control characters and
    non-ASCII escaped, so it cannot forge lines or send escape codes, and cut at `limit`."""
    escaped = str(text).encode("unicode_escape").decode("ascii")
    return escaped if len(escaped) <= limit else escaped[:limit] + "..."


class TokenBucket:
    """`burst` at once, then `rate` a second: what a flood of one sender gets."""

    def __init__(self, burst: float, rate: float):
        self.burst, self.rate = float(burst), float(rate)
        self.tokens, self.when = float(burst), time.monotonic()
        self._lock = threading.Lock()

    def take(self) -> bool:
        """One token, if there is one now."""
        now = time.monotonic()
        with self._lock:
            self.tokens = min(self.burst, self.tokens + (now - self.when) * self.rate)
            self.when = now
            if self.tokens < 1.0:
                return False
            self.tokens -= 1.0
            return True


class ServiceNode:
    """A named service on a Zenoh session (`self.zenoh`). Close it (or use `with`) so no
    callback thread outlives the interpreter. Once `closing` is set (the first thing a
    close() does), a query still to be answered gets an `unavailable` error reply at once
    instead of its handler."""

    closing = False

    def __init__(self, service: str, config: zenoh.Config):
        self.service = service
        self.instance = instance_name()
        self.zenoh = zenoh.open(config)
        self.counters: Counter[str] = Counter()
        self._logged: dict[tuple[str, str], float] = {}
        self._told: dict[tuple[str, str], TokenBucket] = {}
        self._lock = threading.Lock()
        self.started = time.time()
        self._stats = self.zenoh.declare_queryable(
            keys.stats_key(service), self.query_guard(lambda key, payload: dumps(self.stats()))
        )
        self._token = None

    def announce(self) -> None:
        """Declare the liveliness token: call it last, once every key is being served, so
        whoever sees the token can use the service at once."""
        self._token = self.zenoh.liveliness().declare_token(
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

    def _should_log(self, tag: tuple[str, str]) -> bool:
        return self._due(self._logged, tag, LOG_EVERY_S)

    def _may_tell(self, tag: tuple[str, str]) -> bool:
        """Whether the error of `tag` may be published now (ERROR_BURST, ERROR_RATE)."""
        with self._lock:
            bucket = self._told.get(tag)
            if bucket is None:
                if len(self._told) >= MAX_LOG_TAGS:
                    self._told.clear()
                bucket = self._told[tag] = TokenBucket(ERROR_BURST, ERROR_RATE)
        return bucket.take()

    def _due(self, last: dict[tuple[str, str], float], tag: tuple[str, str], every: float):
        """Whether `every` s have passed since `tag` was last let through (and now it is)."""
        now = time.monotonic()
        with self._lock:
            if now - last.get(tag, -1e9) < every:
                return False
            if len(last) >= MAX_LOG_TAGS:
                last.clear()
            last[tag] = now
            return True

    def refuse(self, error: ProtocolError, key: str, user: str | None, session: str | None):
        """Drop a message: publish the error where its sender listens, count it, log it."""
        self.count(f"refused.{error.code}")
        total = self.counters[f"refused.{error.code}"]
        if user and session and self._may_tell((f"{user}/{session}", error.code)):
            try:
                self.zenoh.put(  # BLOCK: the default DROP loses some under load (platform.md)
                    keys.session_key(user, session, "error"),
                    ERROR.dump(
                        service=self.service,
                        code=error.code,
                        message=error.message,
                        key=str(key),
                        count=total,
                    ),
                    congestion_control=zenoh.CongestionControl.BLOCK,
                )
            except zenoh.ZError:
                log.debug("could not publish an error for %s/%s", user, session)
        if self._should_log((f"{user}/{session}", error.code)):
            log.warning(
                "service=%s user=%s session=%s refused %s on %s: %s (total %d)",
                self.service,
                shown(user),
                shown(session),
                error.code,
                shown(key),
                shown(error.message, 500),
                total,
            )

    def failed(self, key: str, user: str | None, session: str | None) -> ProtocolError:
        """A callback failed on a message: log the trace (rate-limited) and refuse it."""
        error = ProtocolError("internal", "the service failed on this message; it was dropped")
        if self._should_log((f"{user}/{session}", "traceback")):
            log.exception("service=%s failed on %s", self.service, shown(key))
        self.refuse(error, key, user, session)
        return error

    def guard(self, callback: Callable[[zenoh.Sample], None]) -> Callable[[zenoh.Sample], None]:
        """A subscriber callback that refuses what it cannot handle instead of raising
        into Zenoh's thread."""

        def guarded(sample: zenoh.Sample) -> None:
            key = str(sample.key_expr)
            try:
                callback(sample)
            except ProtocolError as error:
                self.refuse(error, key, *keys.sender_of(key))
            except Exception:
                self.failed(key, *keys.sender_of(key))

        return guarded

    def answer(
        self, query: zenoh.Query, handler: Callable[[str, bytes], bytes | Future[bytes]]
    ) -> None:
        """Reply to a query with `handler(key, payload)`, or with an error reply whose code
        says what was wrong (`internal` for a failure of the service's own). A handler that
        hands the work on returns a future of the reply: the query is answered when it is
        done, from the thread that did it."""
        key = str(query.key_expr)
        try:
            if self.closing:
                raise ProtocolError("unavailable", f"the {self.service} service is stopping")
            payload = query.payload.to_bytes() if query.payload is not None else b""
            reply = handler(key, payload)
        except Exception as error:
            self.refuse_query(query, error)
            return
        if isinstance(reply, Future):
            reply.add_done_callback(lambda done: self._answer_when_done(query, done))
            return
        self._reply(query, reply)

    def _answer_when_done(self, query: zenoh.Query, done: Future[bytes]) -> None:
        if done.cancelled():  # the service stopped before the work began
            stopping = ProtocolError("unavailable", f"the {self.service} service is stopping")
            self.refuse_query(query, stopping)
            return
        try:
            reply = done.result()
        except Exception as error:
            self.refuse_query(query, error)
            return
        self._reply(query, reply)

    def _reply(self, query: zenoh.Query, reply: bytes) -> None:
        with query:
            try:
                query.reply(query.key_expr, reply)
            except Exception as error:
                self.refuse_query(query, error)

    def refuse_query(self, query: zenoh.Query, error: Exception) -> None:
        """Answer a query with the error reply for `error`: its code for a ProtocolError,
        `internal` (logged with the traceback being handled) for a failure of the service's
        own. Called from an except block, with the exception itself: a handler that raised a
        caught exception again would tie it, its traceback and the frames holding the
        query's payload into a cycle (the robot kept 15 MB per 1,000 megabyte queries)."""
        key = str(query.key_expr)
        user, session = keys.sender_of(key)
        if user is None:
            user, session = keys.control_sender(key)
        with query:
            if isinstance(error, ProtocolError):
                self.count(f"refused.{error.code}")
                if self._should_log((f"{user}/{session}", error.code)):
                    # a new user's first query for what is stored of them is no fault
                    level = logging.INFO if error.code == "unknown_user" else logging.WARNING
                    log.log(
                        level,
                        "service=%s user=%s session=%s refused query %s: %s",
                        self.service,
                        shown(user),
                        shown(session),
                        shown(key),
                        shown(error.message, 500),
                    )
                reply_error(query, error, self.service)
                return
            self.count("refused.internal")
            if self._should_log((f"{user}/{session}", "traceback")):
                log.error(
                    "service=%s query %s failed",
                    self.service,
                    shown(key),
                    exc_info=(type(error), error, error.__traceback__),
                )
            reply_error(
                query, ProtocolError("internal", "the service failed on this query"), self.service
            )

    def query_guard(self, handler: Callable[[str, bytes], bytes]) -> Callable[[zenoh.Query], None]:
        """A queryable callback answering at once, on Zenoh's thread (for quick answers)."""
        return lambda query: self.answer(query, handler)

    def close(self) -> None:
        self.closing = True
        try:
            if self._token is not None:
                self._token.undeclare()
            self._stats.undeclare()
        finally:
            self.zenoh.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def drain(pool: ThreadPoolExecutor, deadline: float) -> bool:
    """Shut a closing service's worker pool down: what it holds still runs (queries are
    answered `unavailable` at once, as `closing` is set), and what runs is waited for until
    `deadline` (time.monotonic()); True if all of it ended. Work that outlives the deadline
    is abandoned to the process's exit (a query gets no reply, which its asker reads as
    `unavailable`)."""
    pool.shutdown(wait=False)
    threads = list(getattr(pool, "_threads", ()))  # the pool's workers (CPython keeps them so)
    for thread in threads:
        thread.join(max(0.0, deadline - time.monotonic()))
    return not any(thread.is_alive() for thread in threads)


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
