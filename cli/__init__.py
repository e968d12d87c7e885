"""The `assist` command line: one module per command, each declaring its own arguments next
to its handler (NAME, HELP, add_arguments(parser), run(args) -> exit code).

assist demo                   # the simulated study through the services, table + plots
assist demo --quick --json    # a small run, one JSON object on stdout
assist up                     # every service on loopback peers, until Ctrl-C
assist status                 # which services are alive, and their counters
assist simulate --users 2     # simulated users as Zenoh clients of running services
assist drive --user alice     # teleoperate from the keyboard: the prediction, feedback
assist guess --user alice     # guess the robot's goal: it learns how you read motion
assist view --user alice --session S   # watch a running session in a window
assist ui                     # the browser pages: participants drive and guess; experimenter
assist router                 # a Zenoh router (for services and clients in client mode)
assist users add alice        # the secure profile's users: each reaches only their own keys
assist certs --host lab.local # the lab's TLS CA and a router's certificate
assist serve robot            # one service in the foreground (assist up runs them all)
assist models list            # every user's current model in the store
assist feedback --user alice  # a user's feedback after each episode: table and PNG
assist eval --user alice       # each stored model version scored on what it had not seen
assist export --out dataset   # the stored episodes as a LeRobot v3 dataset (or --format csv)
assist bench tick --json      # one assistance tick: p50/p99 and length ratio
assist study plan examples/fig2.toml --participant 3   # a study participant's trials
"""

from __future__ import annotations

import argparse
import logging
import sys

from cli import (
    bench,
    certs,
    demo,
    drive,
    eval,
    export,
    feedback,
    guess,
    models,
    router,
    serve,
    simulate,
    status,
    study,
    ui,
    up,
    users,
    view,
)
from cli.parser import Parser

COMMANDS = (
    demo,
    up,
    serve,
    status,
    simulate,
    drive,
    guess,
    ui,
    view,
    router,
    users,
    certs,
    models,
    feedback,
    eval,
    export,
    study,
    bench,
)


def build_parser() -> argparse.ArgumentParser:
    parser = Parser(
        prog="assist",
        description="Assistive teleoperation with interactive learning (policy blending, "
        "goal prediction, simulated users in PyBullet).",
    )
    parser.add_argument("-v", "--verbose", action="store_true", help="log one line per event")
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for command in COMMANDS:
        sub = commands.add_parser(command.NAME, help=command.HELP, description=command.DESCRIPTION)
        command.add_arguments(sub)
        sub.set_defaults(run=command.run)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(
        level=logging.INFO if args.verbose else logging.WARNING,
        format="%(asctime)s %(levelname)s %(name)s %(message)s",
        stream=sys.stderr,
    )
    try:
        return args.run(args)
    except ValueError as exc:  # bad flag values (a --cfg, a config path): say so, no trace
        print(f"assist {args.command}: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("assist: interrupted", file=sys.stderr)
        return 130
