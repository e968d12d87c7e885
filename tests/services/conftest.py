"""What the services tests share (their running services are tests/conftest.py's)."""

from __future__ import annotations

import threading
import time

import zenoh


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
