"""assist bench guessing: how many people guessing at once one legibility service serves.

The legibility service runs as a process on a free loopback port, with a store of its own
and a folder of scene pools of its own (so that no pool was built before), and the scene's
query pool is built once before anything is timed. For N = 4, 8, 16, ...
(doubling from `--first`), N simulated guessers (sim/observers.py, each its own user and
client) each run one guessing session at once: active choice, `--queries` guesses each.
Each guesser watches its snippet at real speed, as on a participant's page (0.5-2 s), and
answers the moment it has played: no time to think, so the load is a person's at its
fastest. `--instant` answers as soon as the snippet arrives instead, which measures how
many choices a second the service makes, not how many people it serves. The
next-snippet round trip (guess sent to the next snippet received) is timed for every
guess. An N is held when its p99 is at most
P99_LIMIT_MS (250) and every session finishes. `sessions_held` is the largest N held
before a failure. `select_ms_p50` is the service's own median time to choose one snippet
(its stats), beside it.

Then, with one guesser guessing on the built scene, a second user starts a session on a
scene never seen, whose pool must be built (10-20 s). `pool_wait_ms_p99` is the first
guesser's next-snippet p99 while that build runs, and `pool_build_s` is how long the new
scene's start took. A guess that waited for the build would show here as seconds.
"""

from __future__ import annotations

import argparse
import tempfile
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import zenoh

from bench.common import percentiles, service_stats
from cli.args import integer
from clients.guesser import GuessingClient, run_simulated_guesser, simulated_answer
from learners.base.scene import Scene
from learners.legibility.observer import layout_of
from services.bus import zenoh_config
from services.supervisor import Supervisor
from sim.observers import draw_observers

P99_LIMIT_MS = 250.0
SEED = 0  # the scene every guesser shares (built before anything is timed)
NEW_SEED = 7  # the scene never seen, for the pool's build


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--queries", type=integer(1, 30), default=10, help="guesses per session (10)"
    )
    parser.add_argument("--first", type=integer(1), default=4, help="the first N (4)")
    parser.add_argument("--max-sessions", type=integer(1), default=64, help="the most N (64)")
    parser.add_argument("--seed", type=int, default=0, help="the observers' draws (0)")
    parser.add_argument(
        "--instant",
        action="store_true",
        help="answer as soon as each snippet arrives, not once it has played (a stress)",
    )


def main(options: argparse.Namespace) -> dict:
    started = time.monotonic()
    watch = not options.instant
    with tempfile.TemporaryDirectory(prefix="guessing-") as folder:
        store = str(Path(folder) / "assist.db")
        services = Supervisor.on_free_ports(
            ("legibility",),
            extra={"legibility": ["--db", store, "--pools", str(Path(folder) / "pools")]},
            verbose=options.verbose,
        )
        with services:
            services.wait_ready()
            with zenoh.open(zenoh_config(connect=services.client_endpoints())) as zsession:
                warm = GuessingClient(zsession, "warm", "w1")
                warm.start(seed=SEED, queries=1, play=False)  # the pool, built untimed
                warm.stop()
                curve, held = [], 0
                n, user = options.first, 0
                while n <= options.max_sessions:
                    point = _point(zsession, n, options.queries, options.seed + user, user, watch)
                    user += n
                    curve.append(point)
                    if not point["held"]:
                        break
                    held = n
                    n *= 2
                select = service_stats(zsession, "legibility").get("select_ms_p50")
                build = _during_a_build(zsession, options.queries, options.seed, watch)
    return {
        "sessions_held": held,
        "p99_limit_ms": P99_LIMIT_MS,
        "select_ms_p50": select,
        "pool_wait_ms_p99": build["p99_ms"],
        "pool_wait_guesses": build["guesses"],
        "pool_build_s": build["build_s"],
        "queries_per_session": options.queries,
        "watching": watch,  # each snippet played at real speed before its answer
        "curve": curve,
        "elapsed_s": time.monotonic() - started,
    }


def _point(
    zsession: zenoh.Session, n: int, queries: int, seed: int, first_user: int, watch: bool
) -> dict:
    """N guessers at once, each a session of `queries` guesses; their round trips."""
    observers = draw_observers(n, seed=seed)

    def one(i: int) -> dict:
        client = GuessingClient(zsession, f"guesser{first_user + i}", "g1")
        rng = np.random.default_rng([seed, i])
        return run_simulated_guesser(client, observers[i], SEED, queries, rng, watch=watch)

    began = time.monotonic()
    with ThreadPoolExecutor(n) as pool:
        runs = list(pool.map(one, range(n)))
    trips = [ms for run in runs for ms in run["roundtrip_ms"]]
    p50, p99 = percentiles(trips, 50, 99)
    done = sum(bool(run["last"]["done"]) for run in runs)
    return {
        "sessions": n,
        "p50_ms": p50,
        "p99_ms": p99,
        "guesses": len(trips),
        "finished": done,
        "seconds": time.monotonic() - began,
        "held": p99 <= P99_LIMIT_MS and done == n,
    }


def _during_a_build(zsession: zenoh.Session, queries: int, seed: int, watch: bool) -> dict:
    """One guesser answering on the built scene while another user's start on a new scene
    waits for its pool; the first's round trips meanwhile, and the start's time."""
    built: dict[str, float] = {}

    def start_new_scene() -> None:
        began = time.monotonic()
        GuessingClient(zsession, "newcomer", "n1").start(seed=NEW_SEED, queries=1, play=False)
        built["s"] = time.monotonic() - began

    observer = draw_observers(1, seed=seed + 999)[0]
    rng = np.random.default_rng([seed, 999])
    trips: list[float] = []
    newcomer = threading.Thread(target=start_new_scene)
    session = 0
    newcomer.start()
    while newcomer.is_alive():  # sessions one after another, until the build is done
        session += 1
        client = GuessingClient(zsession, "regular", f"r{session}")
        started = client.start(seed=SEED, queries=queries, play=False)
        layout = layout_of(Scene.from_dict(started["scene"]))
        snippet, shown = started["snippet"], time.perf_counter()
        while newcomer.is_alive():
            goal, not_sure, _ = simulated_answer(observer, layout, snippet, rng)
            if watch:
                time.sleep(max(0.0, shown + snippet["stop_s"] - time.perf_counter()))
            sent = time.perf_counter()
            reply = client.guess(snippet["query"], goal=goal, not_sure=not_sure)
            trips.append((time.perf_counter() - sent) * 1e3)
            if reply["done"]:
                break
            snippet, shown = reply["snippet"], time.perf_counter()
    newcomer.join()
    return {"p99_ms": percentiles(trips, 99)[0], "guesses": len(trips), "build_s": built.get("s")}


def report(figures: dict) -> list[str]:
    lines = [
        f"{point['sessions']:>3} guessers: next snippet p50 {point['p50_ms']:.1f} ms, p99 "
        f"{point['p99_ms']:.1f} ms, {point['finished']}/{point['sessions']} finished "
        f"({'held' if point['held'] else 'NOT held'})"
        for point in figures["curve"]
    ]
    lines.append(
        f"sessions held {figures['sessions_held']} (p99 <= {P99_LIMIT_MS:.0f} ms, "
        f"{'watching each snippet' if figures['watching'] else 'answering at once'}); one choice "
        f"takes {figures['select_ms_p50']} ms (p50)"
    )
    lines.append(
        f"while a new scene's pool builds ({figures['pool_build_s']:.1f} s): another's next "
        f"snippet p99 {figures['pool_wait_ms_p99']:.1f} ms over {figures['pool_wait_guesses']}"
    )
    return lines
