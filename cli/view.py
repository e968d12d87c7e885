"""assist view: watch a running session in a PyBullet window.

assist view --user alice --session 3f2a9c1e
assist view --user alice --session 3f2a9c1e --screenshot out/view.png --once
"""

from __future__ import annotations

import argparse
import contextlib
import os
import sys
from pathlib import Path

from services.bus import add_zenoh_flags

NAME = "view"
HELP = "watch a running session in a PyBullet window"
DESCRIPTION = (
    "Open a PyBullet window on a running session: its scene (from the robot service), the "
    "arm posed from each state the robot publishes, and the robot's belief over the goals "
    "above each object, the predicted one in red. It steps no physics and sends nothing. "
    "Needs a display."
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--user", required=True, help="the session's user")
    parser.add_argument("--session", required=True, help="the session's name")
    parser.add_argument("--screenshot", type=Path, help="save a PNG of the view once it shows")
    parser.add_argument("--once", action="store_true", help="stop after the screenshot")
    add_zenoh_flags(parser)


@contextlib.contextmanager
def viewer_process(args: argparse.Namespace, user: str, session: str):
    """`assist view` on a session in a process of its own, with the caller's Zenoh flags,
    for as long as the `with` lasts (`assist drive --gui`, `assist guess --gui`)."""
    import subprocess

    from services.bus import flags_from_args

    flags = flags_from_args(args) + [a for e in args.connect for a in ("-e", e)]
    if args.mode:
        flags += ["-m", args.mode]
    viewer = subprocess.Popen(
        [sys.executable, "-m", "cli", "view", "--user", user, "--session", session, *flags],
        stdout=subprocess.DEVNULL,  # the terminal is the caller's screen
        stderr=subprocess.DEVNULL,
    )
    try:
        yield
    finally:
        viewer.terminate()
        viewer.wait(timeout=5)


def run(args: argparse.Namespace) -> int:
    if not os.environ.get("DISPLAY"):
        print("assist view: needs a display (DISPLAY is not set)", file=sys.stderr)
        return 2
    import zenoh

    from clients.viewer import watch
    from protocols.schema import ProtocolError
    from services.bus import DEFAULT_CONNECT, zenoh_config
    from services.supervisor import install_stop_signals

    install_stop_signals()
    with zenoh.open(zenoh_config(args, connect=DEFAULT_CONNECT)) as zsession:
        try:
            with contextlib.suppress(KeyboardInterrupt):
                watch(zsession, args.user, args.session, args.screenshot, args.once)
        except ProtocolError as error:
            print(f"assist view: {error.message}", file=sys.stderr)
            return 2
    return 0
