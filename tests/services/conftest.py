"""What the services tests share (their running services are tests/conftest.py's)."""

from __future__ import annotations

import contextlib
import threading
import time

import zenoh

from services.bus import alive_services, zenoh_config
from services.ports import reserve_ports


class Inbox:
    """Messages arriving on one key, for a test to wait on."""

    def __init__(self, zsession: zenoh.Session, key: str):
        self.items: list[bytes] = []
        self.cond = threading.Condition()
        self.subscriber = zsession.declare_subscriber(key, self._on)

    def _on(self, sample) -> None:
        with self.cond:
            self.items.append(sample.payload.to_bytes())
            self.cond.notify_all()

    def wait(self, predicate, timeout: float = 10.0):
        """The first message (decoded by `predicate`, truthy) arriving within `timeout`."""
        deadline = time.monotonic() + timeout
        seen = 0
        with self.cond:
            while True:
                for item in self.items[seen:]:
                    result = predicate(item)
                    if result:
                        return result
                seen = len(self.items)
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    return None
                self.cond.wait(remaining)

    def close(self) -> None:
        self.subscriber.undeclare()


def until(check, timeout: float = 10.0) -> bool:
    """Whether `check()` came true within `timeout`: a test waits for what it needs (a
    declaration reaching a router, a loop going round), never a fixed time."""
    deadline = time.monotonic() + timeout
    while not check():
        if time.monotonic() > deadline:
            return False
        time.sleep(0.02)
    return True


@contextlib.contextmanager
def served_in_a_thread(serve, service: str, db: str):
    """`serve(config, stop, db=db)` of a service module, on a free loopback port in a thread
    of this process (so a test can break what it calls), until the block ends. Yields a Zenoh
    session connected to it once the service's token is seen, the thread, and the exit
    codes `serve` raised."""
    lease = reserve_ports(1)
    (endpoint,) = lease.endpoints()
    stop, exits = threading.Event(), []

    def run() -> None:
        try:
            serve(zenoh_config(listen=[endpoint]), stop, db=db)
        except SystemExit as exc:
            exits.append(exc.code)

    server = threading.Thread(target=run)
    server.start()
    try:
        with zenoh.open(zenoh_config(connect=[endpoint])) as zsession:
            deadline = time.monotonic() + 30
            while service not in alive_services(zsession, timeout=0.5):
                assert time.monotonic() < deadline and server.is_alive(), exits
            yield zsession, server, exits
    finally:
        stop.set()
        server.join(timeout=10)
        lease.release()
