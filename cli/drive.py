"""assist drive: teleoperate from the keyboard, with live belief bars.

assist drive --user alice --difficulty hard --arbitration aggressive
"""

from __future__ import annotations

import argparse
import contextlib
import os
import sys

from cli.args import number
from cli.session_flags import add_session_flags, session_options
from cli.view import viewer_process
from services.bus import add_zenoh_flags

NAME = "drive"
HELP = "teleoperate from the keyboard, seeing what the robot predicts (and feedback)"
DESCRIPTION = (
    "Start a session for USER on the running services and steer the arm from the keyboard, "
    "watching the goal the robot predicts (--bars: its belief in every goal) and where each "
    "goal is from the hand; after each episode, feedback on how clear the motion was. Keys "
    "toggle a motion on their axis (press again to stop; x stops all): w/s a/d r/f move, "
    "j/l i/k u/o turn, space closes the gripper, n next episode, q quit. A terminal reports "
    "presses, not releases, and repeats only the last key held, so toggles are how two axes "
    "move at once (w then a: diagonally). --gui opens a PyBullet window that follows the "
    "session (it needs a display). Real clock: a person drives in real time."
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--user", required=True, help="your user name (letters, digits, _.-)")
    add_session_flags(parser, clock=False)
    parser.add_argument(
        "--gui", action="store_true", help="also watch the scene in a PyBullet window"
    )
    parser.add_argument(
        "--bars",
        action="store_true",
        help="show the robot's belief in every goal as bars (default: the goal it predicts "
        "and its confidence)",
    )
    parser.add_argument(
        "--timeout",
        type=number(0.0, strict=True),
        default=10.0,
        help="seconds to wait for the services (10)",
    )
    add_zenoh_flags(parser)


def run(args: argparse.Namespace) -> int:
    import zenoh

    from clients.keyboard import Screen, drive
    from clients.runner import SessionRunner
    from clients.session import wait_for_services
    from protocols.schema import ProtocolError
    from services.bus import DEFAULT_CONNECT, zenoh_config

    if not sys.stdin.isatty():
        print("assist drive: needs a terminal (stdin is not a TTY)", file=sys.stderr)
        return 2
    if args.gui and not os.environ.get("DISPLAY"):
        print("assist drive: --gui needs a display (DISPLAY is not set)", file=sys.stderr)
        return 2
    with zenoh.open(zenoh_config(args, connect=DEFAULT_CONNECT)) as zsession:
        try:
            wait_for_services(zsession, timeout=args.timeout)
        except ProtocolError as error:
            print(f"assist drive: {error.message}", file=sys.stderr)
            return 2
        screens: list[Screen] = []
        relay = {  # the screen is made once the session is, but listens from the start
            "error": lambda p: screens and screens[0].on_error(p),
            "demo": lambda p: screens and screens[0].on_demo(p),
            "feedback": lambda p: screens and screens[0].on_feedback(p),
        }
        runner = SessionRunner(
            zsession, args.user, session_options(args, clock="real"), relay, show_belief=True
        )
        screens.append(Screen(runner, bars=args.bars))
        try:
            with _viewer(args, runner.client.user, runner.client.session):
                drive(runner, screens[0])
        finally:
            runner.end()
    return 0


@contextlib.contextmanager
def _viewer(args: argparse.Namespace, user: str, session: str):
    """`assist view` on this session (with --gui), for as long as the drive lasts."""
    if not args.gui:
        yield
        return
    with viewer_process(args, user, session):
        yield
