"""assist simulate: simulated users as Zenoh clients of services of their own.

assist simulate --users 4 --difficulty hard --arbitration aggressive
assist simulate --policy optimised --difficulty wall --clock real --db /tmp/sim.db
assist simulate --use-running -e tcp/127.0.0.1:7451 -e tcp/127.0.0.1:7452
assist simulate --guessers 4 --queries 30      # simulated observers guess instead
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import sys
import tempfile

from cli.args import integer, number
from cli.session_flags import add_session_flags, session_options
from services.bus import add_zenoh_flags
from sim.users import STRATEGIES

NAME = "simulate"
HELP = "run simulated users as Zenoh clients of the services"
DESCRIPTION = (
    f"Simulated users ({', '.join(STRATEGIES)} in turn) each start a session and reach for "
    "goals drawn at random. They get services of their own, started for the run on free "
    "loopback ports, whose goal-learner keeps their demos and models in a store of its own "
    "(a temporary one unless --db gives a file), never your store; --use-running sends them "
    "to the services already running instead. The simulated clock (default) runs faster "
    "than real time; --clock real runs as a person would, at 100 Hz. --guessers N runs N "
    "simulated observers instead (sim/observers.py), each a guessing session of the "
    "legibility service: they answer its snippets, and it learns how each reads motion."
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--users", type=integer(1, 64), default=2, help="users at once (1-64, 2)")
    parser.add_argument("--episodes", type=integer(1), default=2, help="episodes per user (2)")
    add_session_flags(parser)
    parser.add_argument(
        "--strategy", choices=STRATEGIES, help="one strategy for every user (default: in turn)"
    )
    parser.add_argument(
        "--db", help="the store of this run's goal-learner, kept (default: a temporary one)"
    )
    parser.add_argument(
        "--use-running",
        action="store_true",
        help="use the services already running (-e, else the default endpoints): their "
        "goal-learner keeps these users' demos in its store",
    )
    parser.add_argument(
        "--timeout",
        type=number(0.0, strict=True),
        default=10.0,
        help="seconds to wait for running services (10)",
    )
    parser.add_argument(
        "--guessers",
        type=integer(0, 64),
        default=0,
        help="simulated observers guessing the robot's goal instead of users steering (0)",
    )
    parser.add_argument(
        "--queries", type=integer(1, 200), default=30, help="snippets per guesser (30)"
    )
    parser.add_argument(
        "--press",
        action="store_true",
        help="guessers watch whole motions and press when sure (default: the robot stops them)",
    )
    parser.add_argument(
        "--play",
        action="store_true",
        help="the robot plays each guesser's snippets, for `assist view` (default: not)",
    )
    parser.add_argument("--json", action="store_true", help="print one JSON summary")
    add_zenoh_flags(parser)


@contextlib.contextmanager
def _services(args: argparse.Namespace):
    """A Zenoh session with the services the users go to, and a line saying where."""
    import zenoh

    from clients.session import wait_for_services
    from services.bus import DEFAULT_CONNECT, zenoh_config
    from services.supervisor import Supervisor

    if args.use_running:
        with zenoh.open(zenoh_config(args, connect=DEFAULT_CONNECT)) as zsession:
            wait_for_services(zsession, timeout=args.timeout)
            yield zsession, "the running services; their goal-learner keeps the demos"
        return
    with tempfile.TemporaryDirectory(prefix="assist-simulate-") as folder:
        db = args.db or os.path.join(folder, "assist.db")
        supervisor = Supervisor.on_free_ports(
            extra={"goal-learner": ["--db", db]},
            log_path=os.path.join(folder, "services.log"),
            verbose=args.verbose,
        )
        with supervisor:
            supervisor.wait_ready()
            config = zenoh_config(connect=supervisor.client_endpoints())
            kept = "" if args.db else " (temporary: --db FILE keeps it)"
            with zenoh.open(config) as zsession:
                yield zsession, f"services of their own; their store: {db}{kept}"


def run(args: argparse.Namespace) -> int:
    from clients.simulated import simulate_users
    from protocols.schema import ProtocolError

    def report(user: str, goal: int, result) -> None:
        if not args.json:
            print(
                f"{user:<24} goal {goal}  {'success' if result.success else 'failure':<8} "
                f"{result.time_s:6.2f} s  right {result.frac_correct:4.0%}  "
                f"settled at {result.settled_at:4.2f}",
                flush=True,
            )

    with contextlib.ExitStack() as stack:
        try:
            zsession, where = stack.enter_context(_services(args))
        except ProtocolError as error:
            print(f"assist simulate: {error.message}", file=sys.stderr)
            return 2
        except (RuntimeError, TimeoutError) as error:  # e.g. a --db another learner writes
            print(f"assist simulate: its services did not start: {error}", file=sys.stderr)
            return 2
        print(f"assist simulate: the users go to {where}", file=sys.stderr)
        if args.guessers:
            try:
                return _guessers(zsession, args)
            except ProtocolError as error:  # e.g. no legibility service among the running
                print(f"assist simulate: {error}", file=sys.stderr)
                return 2
        results = [
            r
            for _, r in simulate_users(
                zsession,
                args.users,
                args.episodes,
                session_options(args),
                args.seed,
                args.strategy,
                on_episode=report,
            )
        ]
    count = max(1, len(results))
    summary = {
        "episodes": len(results),
        "success_rate": sum(r.success for r in results) / count,
        "time_s": sum(r.time_s for r in results) / count,
        "frac_correct": sum(r.frac_correct for r in results) / count,
    }
    if args.json:
        print(json.dumps(summary))
    else:
        print(
            f"{summary['episodes']} episodes: success {summary['success_rate']:.0%}, "
            f"mean time {summary['time_s']:.2f} s, prediction right {summary['frac_correct']:.0%}"
        )
    return 0


def _guessers(zsession, args: argparse.Namespace) -> int:
    """Simulated observers, one guessing session each, at once (a thread each)."""
    from concurrent.futures import ThreadPoolExecutor

    import numpy as np

    from clients.guesser import GuessingClient, run_simulated_guesser
    from learners.legibility.committee import padded
    from sim.observers import draw_observers

    observers = draw_observers(args.guessers, args.seed)

    def one(index: int) -> dict:
        observer = observers[index]
        client = GuessingClient(zsession, f"observer-{args.seed}-{index}")
        rng = np.random.default_rng([args.seed, index])
        session = run_simulated_guesser(
            client, observer, args.seed, args.queries, rng, press=args.press, play=args.play
        )
        learned = np.array(session["last"]["weights"])
        truth = padded(observer.weights, len(learned))  # its three cues, none of the bank's others
        cosine = float(learned @ truth / np.linalg.norm(learned)) / float(np.linalg.norm(truth))
        row = {
            "user": client.user,
            "answered": session["last"]["answered"],
            "model_version": session["last"]["model_version"],
            "alignment": cosine,
            "roundtrip_ms_p50": float(np.median(session["roundtrip_ms"])),
            "observer": observer.describe(),
        }
        if not args.json:
            print(
                f"{row['user']:<24} {row['answered']:3d} guesses  v{row['model_version']:<4d} "
                f"alignment {cosine:.3f}  guess -> next {row['roundtrip_ms_p50']:.0f} ms p50",
                flush=True,
            )
        return row

    with ThreadPoolExecutor(max_workers=args.guessers) as pool:
        rows = list(pool.map(one, range(args.guessers)))
    if args.json:
        print(json.dumps({"guessers": rows}))
    else:
        mean = sum(r["alignment"] for r in rows) / len(rows)
        print(f"{len(rows)} guessers: mean alignment {mean:.3f} with their true cue weights")
    return 0
