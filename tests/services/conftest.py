"""Services started as real processes on free loopback ports, multicast off."""

from __future__ import annotations

import threading
import time

import pytest
import zenoh

from services.bus import zenoh_config
from services.supervisor import Supervisor


@pytest.fixture(scope="session")
def services(tmp_path_factory):
    """One set of services for every test that needs running ones (each test its own
    user names, so they stay apart)."""
    log = tmp_path_factory.mktemp("services") / "services.log"
    supervisor = Supervisor.on_free_ports(log_path=log)
    supervisor.start()
    try:
        supervisor.wait_ready()
        yield supervisor
    finally:
        supervisor.stop()


@pytest.fixture
def zsession(services):
    with zenoh.open(zenoh_config(connect=services.client_endpoints())) as zsession:
        yield zsession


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
