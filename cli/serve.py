"""assist serve: one service in the foreground, until Ctrl-C.

assist serve robot -l tcp/127.0.0.1:7451
assist serve goal-learner --db /var/lib/assist/assist.db
"""

from __future__ import annotations

import argparse
import contextlib

from services.bus import add_zenoh_flags
from services.registry import SERVICES

NAME = "serve"
HELP = "run one service in the foreground"
DESCRIPTION = (
    "Run one service in this process until Ctrl-C (`assist up` starts them all). Listens on "
    "the service's loopback endpoint unless -l says otherwise."
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    services = parser.add_subparsers(dest="service", required=True, metavar="SERVICE")
    for spec in SERVICES:
        sub = services.add_parser(
            spec.name,
            help=spec.summary,
            description=f"The {spec.name} service: {spec.summary}. Listens on "
            f"{spec.endpoint()} unless -l says otherwise.",
        )
        for flag in spec.flags:
            sub.add_argument(flag.name, default=flag.default, help=flag.help)
        add_zenoh_flags(sub)


def run(args: argparse.Namespace) -> int:
    from services.bus import zenoh_config
    from services.registry import serve, spec_of
    from services.supervisor import install_stop_signals

    install_stop_signals()
    spec = spec_of(args.service)
    config = zenoh_config(args, listen=[spec.endpoint()])
    flags = {flag.dest: getattr(args, flag.dest) for flag in spec.flags}
    with contextlib.suppress(KeyboardInterrupt):
        serve(spec.name, config, **flags)
    return 0
