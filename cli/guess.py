"""assist guess: guess where the robot is reaching, so it learns how you read its motion.

assist guess --user alice
assist guess --user alice --gui --press --queries 20
"""

from __future__ import annotations

import argparse
import contextlib
import os
import sys
import time

from cli.args import integer, number
from cli.view import viewer_process
from services.bus import add_zenoh_flags

NAME = "guess"
HELP = "guess where the robot is reaching: it learns how you read its motion"
DESCRIPTION = (
    "Start a guessing session for USER on the running services (the legibility service). "
    "The robot plays a short motion toward one of the objects and stops; type the number "
    "of the object you think it is reaching for, or n if you are not sure (q quits). Each "
    "answer updates and stores your observer model, which a `--policy legible` session's "
    "assistance is then made for. Watch the motions with --gui (a PyBullet window that "
    "follows the robot; it needs a display) or, from another machine, with `assist view "
    "USER SESSION`; without --gui each motion is also sketched in the terminal, seen from "
    "above. --press shows whole motions: press Enter as soon as you are sure, then type the "
    "object (the terminal then draws the scene alone, not to give the motion away)."
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--user", required=True, help="your user name (letters, digits, _.-)")
    parser.add_argument("--session", help="the session's name (default: drawn)")
    parser.add_argument("--seed", type=integer(0), default=0, help="the scene's seed (0)")
    parser.add_argument("--queries", type=integer(1, 200), default=20, help="motions to guess (20)")
    parser.add_argument(
        "--press", action="store_true", help="whole motions: press Enter once you are sure"
    )
    parser.add_argument("--gui", action="store_true", help="watch the robot in a PyBullet window")
    parser.add_argument(
        "--timeout",
        type=number(0.0, strict=True),
        default=10.0,
        help="seconds to wait for the legibility service (10)",
    )
    add_zenoh_flags(parser)


def run(args: argparse.Namespace) -> int:
    if args.gui and not os.environ.get("DISPLAY"):
        print(
            "assist guess: --gui needs a display (DISPLAY is not set). Without --gui the "
            "robot still plays each motion: watch it with `assist view --user USER --session "
            "SESSION` where there is a display, or answer from the terminal's sketch of each "
            "motion.",
            file=sys.stderr,
        )
        return 2
    import zenoh

    from clients.guess_prompt import Lines, MotionClock, Quit, describe_scene, guess_session
    from clients.guesser import START_TIMEOUT_S, GuessingClient
    from protocols.schema import ProtocolError
    from services.bus import DEFAULT_CONNECT, zenoh_config

    def say(line: str) -> None:
        print(line, flush=True)

    with zenoh.open(zenoh_config(args, connect=DEFAULT_CONNECT)) as zsession:
        if not _legibility_alive(zsession, args.timeout):
            print(
                "assist guess: no legibility service answers (start the services with "
                "`assist up`, or point -e at them)",
                file=sys.stderr,
            )
            return 2
        try:
            client = GuessingClient(zsession, args.user, args.session)
        except ProtocolError as error:
            print(f"assist guess: {error.message}", file=sys.stderr)
            return 2
        clock = MotionClock(zsession, client.user, client.session)
        say(f"Starting guessing session {client.session} (building the scene's motions)...")
        try:
            started = client.start(
                seed=args.seed, queries=args.queries, press=args.press, play=True
            )
        except ProtocolError as error:
            print(f"assist guess: {error.message}", file=sys.stderr)
            return 2
        say(f"Watch the robot: assist view --user {client.user} --session {client.session}")
        say("The objects:")
        for line in describe_scene(started["scene"]):
            say(line)
        try:
            with _viewer(args, client.user, client.session, clock, START_TIMEOUT_S):
                last = guess_session(
                    client, started, Lines(sys.stdin.fileno()), say, clock, draw=not args.gui
                )
        except Quit:
            last = None
        finally:
            clock.close()
        if last is None:
            say("Stopped: every answer so far is stored.")
        else:
            from learners.legibility.cue_bank import BANK

            read = sorted(zip(last["weights"], BANK, strict=True), reverse=True)[:3]
            weights = ", ".join(f"{cue} {w:.2f}" for w, cue in read)
            say(
                f"Done: {last['answered']} answers, observer model v{last['model_version']} "
                f"(the cues you read most: {weights})."
            )
    return 0


def _legibility_alive(zsession, timeout: float) -> bool:
    from services.bus import alive_services

    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if "legibility" in alive_services(zsession, timeout=0.5):
            return True
        time.sleep(0.1)
    return False


@contextlib.contextmanager
def _viewer(args: argparse.Namespace, user: str, session: str, clock, timeout: float):
    """`assist view` on the session's world (with --gui), once the robot has opened it."""
    if not args.gui:
        yield
        return
    deadline = time.monotonic() + timeout
    while clock.states == 0 and time.monotonic() < deadline:  # the world is being built
        time.sleep(0.1)
    with viewer_process(args, user, session):
        yield
