"""What a service that writes the store shares (the goal-learner, the legibility service):
one worker thread opens the store as its role's writer and takes the service's inbox (the
queries and samples that write) in the order they came; quick reads are answered on Zenoh's
threads from a reading connection per thread.

The writer lock is taken before the service announces itself: with another writer of its
role on the file it refuses to start, saying which (`serve` exits 1). The store failing
under the worker (an sqlite3.Error, but for a constraint's, while it takes an item) is no
fault of the message, so the message is not refused but left unanswered, to be sent again,
and the worker ends: the service withdraws its liveliness token at once (nobody should
count on it any more) and `serve` exits 1, so its supervisor starts it again. While it
stops, the queries still queued are dropped unanswered, for the next instance to answer.
"""

from __future__ import annotations

import logging
import queue
import sqlite3
import threading
from collections.abc import Callable
from concurrent.futures import Future

import zenoh

from protocols.replies import model_reply
from protocols.schema import ProtocolError
from services.node import CLOSE_WAIT_S, ServiceNode
from services.store import Store, StoreError

log = logging.getLogger("assist.store_worker")


class StoreFailed(BaseException):
    """The store failed under the worker: not the message's fault, so it is not refused
    (no reply: its sender sends it again) and the worker ends. A BaseException, so that
    the guards, which refuse any Exception, let it through."""


def _store_failing_as_fatal(take: Callable, *args):
    """`take(*args)`, the store failing under it (an sqlite3.Error) as StoreFailed. A write
    the stored rows refuse (sqlite3.IntegrityError: a guessing session's name used again,
    its query stored already) is the message's doing, not the store failing: it goes
    through, and the message is refused as a failure on it (`internal`)."""
    try:
        return take(*args)
    except sqlite3.IntegrityError:
        raise
    except sqlite3.Error as exc:
        raise StoreFailed(f"the store failed: {exc}") from exc


class StoreWorker(ServiceNode):
    """A service whose worker thread owns the store's writing connection (the writer role
    named as the service: services/locks.py WRITER_ROLES).
    Subclasses declare what they serve with `_inbox_queries`, `_inbox_samples` and
    `_quick_queries` (undeclared at close), then `announce()`; they take the inbox's
    queries in `take_query` (its reply) and its samples in `take_sample`. Raises
    StoreLocked (before any Zenoh session is opened) when another writer of the role holds
    the store; `dead` is set if the worker dies."""

    def __init__(self, service: str, config: zenoh.Config, db: str | None):
        self.db = db
        self.dead = threading.Event()
        self._role = service
        self._stopping = threading.Event()
        self._inbox: queue.Queue = queue.Queue()
        self._reader = threading.local()
        self._declared: list = []
        opened: queue.Queue[BaseException | None] = queue.Queue()
        self._worker = threading.Thread(
            target=self._work, args=(opened,), name=service, daemon=True
        )
        self._worker.start()
        if (failure := opened.get()) is not None:
            raise failure
        try:
            super().__init__(service, config)
        except BaseException:
            self._inbox.put(None)
            raise

    # --- what the service serves -----------------------------------------------------------

    def _inbox_queries(self, key: str) -> None:
        """Queries on `key` go to the worker, answered in order by `take_query`."""
        self._declared.append(self.zenoh.declare_queryable(key, self._inbox.put))

    def _inbox_samples(self, key: str) -> None:
        """Samples on `key` go to the worker, taken in order by `take_sample`."""
        self._declared.append(self.zenoh.declare_subscriber(key, self._inbox.put))

    def _quick_queries(self, key: str, handler: Callable[[str, bytes], bytes]) -> None:
        """Queries on `key` answered at once on Zenoh's thread (reads: use `_store()`)."""
        self._declared.append(self.zenoh.declare_queryable(key, self.query_guard(handler)))

    # --- the worker: the inbox in order, on the thread that owns the writing connection ---

    def _work(self, opened: queue.Queue) -> None:
        """Open the store as its writer (telling __init__ how that went), then take the
        inbox in order until None; anything escaping ends the service (`_die`)."""
        try:
            store = Store(self.db, writer=True, role=self._role)  # the connection is this thread's
        except BaseException as exc:
            opened.put(exc)
            return
        opened.put(None)
        try:
            while (item := self._inbox.get()) is not None:
                if self._stopping.is_set() and isinstance(item, zenoh.Query):
                    item.drop()  # unanswered: its sender sends it again to the next instance
                    continue
                self._take(store, item)
        except BaseException:
            log.exception("service=%s instance=%s worker died", self.service, self.instance)
            self._die()
        finally:
            store.close()

    def _take(self, store: Store, item: zenoh.Query | zenoh.Sample) -> None:
        """A query (answered) or a sample, refused the way every service refuses; the store
        failing goes through, as StoreFailed."""
        if isinstance(item, zenoh.Query):
            wanted = self.not_ready(item)
            if wanted is not None:  # back in the inbox when ready; the others go on meanwhile
                wanted.add_done_callback(lambda _: self._inbox.put(item))
                return
            self.answer(
                item,
                lambda key, payload: _store_failing_as_fatal(self.take_query, store, key, payload),
            )
            return
        self.guard(lambda sample: _store_failing_as_fatal(self.take_sample, store, sample))(item)

    def not_ready(self, query: zenoh.Query) -> Future | None:
        """What a query of the inbox must wait for (work made elsewhere, a future), before
        `take_query` takes it; None: take it now."""
        return None

    def take_query(self, store: Store, key: str, payload: bytes) -> bytes | Future[bytes]:
        """The reply to a query of the inbox (a ProtocolError refuses it), or a future of it
        for work handed on: the query is answered when it is done (ServiceNode.answer)."""
        raise NotImplementedError(f"the {self.service} service takes no queries in order")

    def take_sample(self, store: Store, sample: zenoh.Sample) -> None:
        """A sample of the inbox taken (a ProtocolError refuses it)."""
        raise NotImplementedError(f"the {self.service} service takes no samples in order")

    def _die(self) -> None:
        """Withdraw the liveliness token now (nobody should count on this service any
        more) and tell `serve` to exit."""
        with self._lock:
            token, self._token = self._token, None
        if token is not None:
            token.undeclare()
        self.dead.set()

    # --- reads, from the store (a reading connection per thread) ---------------------------

    def _store(self) -> Store:
        store = getattr(self._reader, "store", None)
        if store is None:
            store = self._reader.store = Store(self.db)
        return store

    def _model_query(self, user: str, kind: str, what: str) -> bytes:
        """The reply of a model query; `unknown_user` for a user with no model of `kind`."""
        try:
            return model_reply(self._store(), user, kind, what)
        except StoreError as exc:
            raise ProtocolError("unknown_user", str(exc)) from None

    def _worker_stopped(self) -> None:
        """What a service does once its worker is stopped, before its session closes."""

    def close(self) -> None:
        """Stop answering, let the worker finish the item it is on (queries still queued go
        unanswered, to be sent again), and close. A worker still busy after CLOSE_WAIT_S is
        left to the process's exit: the store's writes are transactions, and the query it
        was on, unanswered, is sent again."""
        self.closing = True
        try:
            for declared in self._declared:
                declared.undeclare()
            self._stopping.set()
            self._inbox.put(None)
            self._worker.join(timeout=CLOSE_WAIT_S)
            self._worker_stopped()
        finally:
            super().close()


def serve_until_stopped(
    service: str, make: Callable[[], StoreWorker], stop: threading.Event | None, db: str | None
) -> None:
    """Run the service `make()` gives until `stop` (or Ctrl-C); SystemExit(1) when the store
    cannot be had (the reason is the last line logged) or the worker died, so a supervisor
    starts it again."""
    stop = stop or threading.Event()
    try:
        worker = make()
    except (StoreError, sqlite3.Error, OSError) as exc:
        log.error("service=%s refused to start: %s", service, exc)
        raise SystemExit(1) from None
    with worker:
        log.info("service=%s instance=%s up db=%s", service, worker.instance, db)
        while not worker.dead.is_set() and not stop.wait(0.05):
            pass
    if worker.dead.is_set():
        log.error("service=%s instance=%s exits: its worker died", service, worker.instance)
        raise SystemExit(1)
