"""The flags of a session's options (protocols/messages.py SessionOptions), for the commands
that start sessions; their choices and defaults come from the session-start schema."""

from __future__ import annotations

import argparse

from cli.args import arbitration, arbitration_help, integer
from protocols.messages import CLOCKS, POLICIES, SCENE_KINDS, SessionOptions


def add_session_flags(parser: argparse.ArgumentParser, clock: bool = True) -> None:
    defaults = SessionOptions()
    parser.add_argument(
        "--difficulty",
        choices=SCENE_KINDS,
        default=defaults.difficulty,
        help=f"the kind of scene (default {defaults.difficulty})",
    )
    parser.add_argument(
        "--arbitration",
        type=arbitration,
        default=defaults.arbitration,
        help=arbitration_help(defaults.arbitration),
    )
    parser.add_argument(
        "--policy",
        choices=POLICIES,
        default=defaults.policy,
        help="the robot's P: the straight line to the predicted goal, the next step along "
        "the trajectory optimiser's path to it, or along motion this user reads early (made "
        "for their observer model from `assist guess`; without one, the optimiser's) "
        f"(default {defaults.policy})",
    )
    parser.add_argument(
        "--seed", type=integer(0), default=defaults.seed, help="seed of the scene (default 0)"
    )
    if clock:
        parser.add_argument(
            "--clock",
            choices=CLOCKS,
            default="sim",
            help="sim: as fast as the services go, in lockstep; real: at 100 Hz (default sim)",
        )


def session_options(args: argparse.Namespace, clock: str | None = None) -> SessionOptions:
    return SessionOptions(
        seed=args.seed,
        difficulty=args.difficulty,
        arbitration=args.arbitration,
        clock=clock or args.clock,
        policy=args.policy,
    )
