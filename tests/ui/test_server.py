"""The server's relay to a page: states and beliefs at most RELAY_S apart, the latest of each
and never held back, everything else as it comes."""

import asyncio

from ui.server import RELAY_S, Relay


def test_states_and_beliefs_are_relayed_at_most_so_often_the_latest_and_the_last_sent():
    async def main():
        queue: asyncio.Queue[str] = asyncio.Queue()
        relay = Relay(asyncio.get_running_loop(), queue)
        for i in range(10):
            relay.offer("state", f"state {i}")
            relay.offer("belief", f"belief {i}")
        relay.offer("error", "an error")  # never held
        assert [queue.get_nowait() for _ in range(queue.qsize())] == [
            "state 0",
            "belief 0",
            "an error",
        ]
        await asyncio.sleep(2 * max(RELAY_S.values()))
        assert sorted(queue.get_nowait() for _ in range(queue.qsize())) == [
            "belief 9",
            "state 9",
        ]
        await asyncio.sleep(2 * max(RELAY_S.values()))
        relay.offer("state", "state 10")  # long after the last: at once
        assert queue.get_nowait() == "state 10"

    asyncio.run(main())
