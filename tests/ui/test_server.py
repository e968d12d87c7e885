"""The server's relay to a page: states and beliefs at most RELAY_S apart, the latest of each
and never held back, everything else as it comes."""

import asyncio
import json

from ui.server import RELAY_S, Relay


def _drained(queue: asyncio.Queue) -> list:
    """The events waiting, as (topic, body)."""
    events = [json.loads(queue.get_nowait()) for _ in range(queue.qsize())]
    return [(e["topic"], e["body"]) for e in events]


def test_states_and_beliefs_are_relayed_at_most_so_often_the_latest_and_the_last_sent():
    async def main():
        queue: asyncio.Queue[str] = asyncio.Queue()
        relay = Relay(asyncio.get_running_loop(), queue)
        for i in range(10):
            relay.offer("state", json.dumps({"tick": i}))
            relay.offer("belief", json.dumps({"tick": i}))
        relay.offer("error", '{"code":"x"}')  # never held
        assert _drained(queue) == [
            ("state", {"tick": 0}),
            ("belief", {"tick": 0}),
            ("error", {"code": "x"}),
        ]
        await asyncio.sleep(2 * max(RELAY_S.values()))
        assert sorted(_drained(queue)) == [("belief", {"tick": 9}), ("state", {"tick": 9})]
        await asyncio.sleep(2 * max(RELAY_S.values()))
        relay.offer("state", '{"tick":10}')  # long after the last: at once
        assert _drained(queue) == [("state", {"tick": 10})]

    asyncio.run(main())
