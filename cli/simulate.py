"""assist simulate: simulated users as Zenoh clients of running services.

assist simulate --users 4 --difficulty hard --arbitration aggressive
assist simulate --policy optimised --difficulty wall --clock real
"""

from __future__ import annotations

import argparse
import json
import sys

from cli.args import integer, number
from cli.session_flags import add_session_flags, session_options
from services.bus import add_zenoh_flags
from sim.users import STRATEGIES

NAME = "simulate"
HELP = "run simulated users as Zenoh clients of running services"
DESCRIPTION = (
    f"Simulated users ({', '.join(STRATEGIES)} in turn) each start a session on the running "
    "services and reach for goals drawn at random. The simulated clock (default) runs faster "
    "than real time; --clock real runs as a person would, at 100 Hz."
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--users", type=integer(1, 64), default=2, help="users at once (1-64, 2)")
    parser.add_argument("--episodes", type=integer(1), default=2, help="episodes per user (2)")
    add_session_flags(parser)
    parser.add_argument(
        "--strategy", choices=STRATEGIES, help="one strategy for every user (default: in turn)"
    )
    parser.add_argument(
        "--timeout",
        type=number(0.0, strict=True),
        default=10.0,
        help="seconds to wait for the services (10)",
    )
    parser.add_argument("--json", action="store_true", help="print one JSON summary")
    add_zenoh_flags(parser)


def run(args: argparse.Namespace) -> int:
    import zenoh

    from clients.session import wait_for_services
    from clients.simulated import simulate_users
    from protocols.schema import ProtocolError
    from services.bus import DEFAULT_CONNECT, zenoh_config

    def report(user: str, goal: int, result) -> None:
        if not args.json:
            print(
                f"{user:<24} goal {goal}  {'success' if result.success else 'failure':<8} "
                f"{result.time_s:6.2f} s  right {result.frac_correct:4.0%}  "
                f"settled at {result.settled_at:4.2f}",
                flush=True,
            )

    with zenoh.open(zenoh_config(args, connect=DEFAULT_CONNECT)) as zsession:
        try:
            wait_for_services(zsession, timeout=args.timeout)
        except ProtocolError as error:
            print(f"assist simulate: {error.message}", file=sys.stderr)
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
