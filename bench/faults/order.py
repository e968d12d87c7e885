"""Per-session order under load: a close, then the next episode, as the protocol says.

USERS real-clock users at once, each a client of the services (clients/session.py) in this
process: per episode it sends inputs at 100 Hz for a while, then the close, waits 50 ms and
asks for the next episode, `switches` times. A switch is kept in order when the episode it
closed ended `closed` (not `restarted`: the close handled after the query) and no input of
the user was refused as `episode_over` (the close landed on the next episode). Violations
count the switches that were not.
"""

from __future__ import annotations

import threading
import time
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import zenoh

from clients.session import SessionClient
from protocols.messages import DEMO, ERROR, SessionOptions
from protocols.pacing import CycleTimer
from protocols.teleop import UserInput

USERS = 4
RATE_HZ = 100.0
CLOSE_WAIT_S = 0.05
DEMO_WAIT_S = 10.0


def _user(zsession: zenoh.Session, name: str, switches: int, rng: np.random.Generator) -> dict:
    outcomes: dict[int, str] = {}
    refused: list[dict] = []
    ready = threading.Condition()

    def on_demo(payload: bytes) -> None:
        demo = DEMO.parse(payload)
        with ready:
            outcomes[demo["episode"]] = demo["outcome"]
            ready.notify_all()

    def on_error(payload: bytes) -> None:
        refused.append(ERROR.parse(payload))

    client = SessionClient.start(
        zsession,
        name,
        SessionOptions(clock="real", arbitration="timid"),
        subscriptions={"demo": on_demo, "error": on_error},
    )
    closed = []
    try:
        for _ in range(switches):
            timer = CycleTimer(1.0 / RATE_HZ, max_lag_s=None)
            direction = rng.normal(size=3) * 0.02
            for _ in range(int(rng.uniform(0.5, 1.5) * RATE_HZ)):
                timer.wait()
                client.send(UserInput(direction, np.zeros(3)))
            client.send(UserInput(np.zeros(3), np.zeros(3), close=True))
            closed.append(client.episode)
            time.sleep(CLOSE_WAIT_S)
            client.next_episode()
        client.end()
        with ready:
            ready.wait_for(lambda: all(e in outcomes for e in closed), DEMO_WAIT_S)
    finally:
        client.close()
    over = [e for e in refused if e["code"] == "episode_over"]
    wrong = [e for e in closed if outcomes.get(e) != "closed"]
    return {"switches": len(closed), "wrong_outcome": len(wrong), "episode_over": len(over)}


def order_under_load(zsession: zenoh.Session, switches: int, seed: int) -> dict:
    """{"switches", "violations", ...} over USERS users at once."""
    with ThreadPoolExecutor(USERS, thread_name_prefix="order-user") as pool:
        results = list(
            pool.map(
                lambda i: _user(
                    zsession, f"order-{seed}-{i}", switches, np.random.default_rng([seed, i])
                ),
                range(USERS),
            )
        )
    return {
        "switches": sum(r["switches"] for r in results),
        "violations": sum(r["wrong_outcome"] + (r["episode_over"] > 0) for r in results),
        "wrong_outcomes": sum(r["wrong_outcome"] for r in results),
        "episode_over_refusals": sum(r["episode_over"] for r in results),
        "users": USERS,
    }
