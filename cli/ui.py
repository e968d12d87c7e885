"""assist ui: the web pages for participants and experimenters, on the running services.

assist ui                        # http://127.0.0.1:8470/ and /experimenter
assist ui --port 9000
assist ui --db /tmp/assist.db    # the experimenter's scores (assist eval) from this store
assist ui --bind 0.0.0.0 --public   # other machines may connect: anyone can drive
assist ui --bind 0.0.0.0 --public --https ~/.config/assist/tls --auth users
                                 # pages over HTTPS, each logging in (docs/security.md)
"""

from __future__ import annotations

import argparse
import sys

from cli.args import integer, number
from services.bus import add_zenoh_flags

NAME = "ui"
HELP = "serve the browser pages: drive, guess and feedback for participants; an experimenter's page"
DEFAULT_PORT = 8470
DESCRIPTION = (
    "Serve the participant's page (/ : a 3D view of the robot, driving with the keys of "
    "`assist drive` or a gamepad, guessing where the robot reaches, the feedback after each "
    "episode) and the experimenter's page (/experimenter: set up a participant's session, "
    "see the services and a participant's history and scores). It is one more client of the "
    "running services (`assist up`), adds no learning, and serves everything the pages load "
    "from this machine. --db names the store the scores (assist eval) are read from. It "
    "listens on loopback unless --bind names another address, which needs --public as well; "
    "beyond loopback, --auth (each page logs in by the users file) and --https (the pages "
    "over TLS, with `assist certs --pages`' certificate) keep participants apart "
    "(docs/security.md). Ctrl-C stops it."
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_page_arguments(parser)
    parser.add_argument(
        "--db",
        help="the store the experimenter's scores (assist eval) read; default: $ASSIST_DB, "
        "else ~/.local/share/assist/assist.db, where it exists (else no scores)",
    )
    parser.add_argument(
        "--study",
        metavar="PROTOCOL",
        help="a study's protocol file: the experimenter's page enrols its participants, "
        "whose pages then run it (docs/study.md)",
    )
    parser.add_argument("--study-records", help="the study's records (default studies/NAME.db)")


def add_page_arguments(parser: argparse.ArgumentParser) -> None:
    """Where the pages listen, and the services they reach (`assist study run` too)."""
    parser.add_argument(
        "--port",
        type=integer(0, 65535),
        default=DEFAULT_PORT,
        help=f"port ({DEFAULT_PORT}; 0: any)",
    )
    parser.add_argument("--bind", default="127.0.0.1", help="address to listen on (127.0.0.1)")
    parser.add_argument(
        "--public", action="store_true", help="allow --bind beyond loopback (prints a warning)"
    )
    parser.add_argument(
        "--https",
        metavar="DIR",
        help="serve the pages over HTTPS with DIR's pages.pem and pages.key "
        "(assist certs --dir DIR --pages HOST)",
    )
    parser.add_argument(
        "--timeout",
        type=number(0.0, strict=True),
        default=10.0,
        help="seconds to wait for the services (10)",
    )
    add_zenoh_flags(parser)


def _store(given: str | None):
    """The store to score from: --db must exist; without it, the default where it exists."""
    from services.store import StoreError, existing_path

    try:
        return existing_path(given)
    except StoreError:
        if given is not None:
            raise
        return None


def run(args: argparse.Namespace) -> int:
    from services.store import StoreError

    try:
        store = _store(args.db)
    except StoreError as error:
        print(f"assist ui: {error}", file=sys.stderr)
        return 1

    def ready(url: str) -> None:
        print(f"participants: {url}?user=NAME   experimenter: {url}experimenter", flush=True)

    if args.study is None:
        return serve_pages(args, "assist ui", ready, store)
    from study.protocol import ProtocolFileError, load
    from study.records import StudyRecords
    from ui.study_page import StudyHost

    try:
        protocol = load(args.study)
    except ProtocolFileError as error:
        print(f"assist ui: {error}", file=sys.stderr)
        return 2
    with StudyRecords(study_records_path(protocol, args.study_records)) as records:
        return serve_pages(
            args,
            "assist ui",
            ready,
            store,
            study_of=lambda zsession: StudyHost(zsession, protocol, records),
        )


def study_records_path(protocol, given: str | None):
    """A study's records file: the one given, else studies/NAME.db (its folder made)."""
    from pathlib import Path

    path = Path(given) if given else Path("studies") / f"{protocol.name}.db"
    path.parent.mkdir(parents=True, exist_ok=True)
    return path


def serve_pages(args: argparse.Namespace, prog: str, ready, store=None, study_of=None) -> int:
    """The pages on the running services until Ctrl-C; `ready(url)` once listening;
    `study_of(zsession)`, a study for its participants' pages (`assist study run`)."""
    import asyncio

    import zenoh

    from clients.session import wait_for_services
    from protocols.schema import ProtocolError
    from services.bus import DEFAULT_CONNECT, zenoh_config
    from services.supervisor import install_stop_signals
    from ui.server import check_bind, serve, vendor_missing

    # Ctrl-C as every command takes it: a repeat within a second (the terminal signals the
    # whole group, `assist up` its child again) does not cut the stop short
    install_stop_signals()

    try:
        check_bind(args.bind, args.public)
    except ValueError as error:
        print(f"{prog}: {error}", file=sys.stderr)
        return 2
    missing = vendor_missing()
    if missing:
        print(
            f"{prog}: the pages' scripts are not installed ({', '.join(missing)}); "
            "run bash scripts/setup.sh",
            file=sys.stderr,
        )
        return 1
    tls = None
    if args.https:
        from pathlib import Path

        from services.certs import pages_tls

        try:
            tls = pages_tls(Path(args.https))
        except (OSError, ValueError) as error:  # ssl.SSLError is an OSError
            print(f"{prog}: --https: {error}", file=sys.stderr)
            return 2
    if args.public and not getattr(args, "auth", None):
        print(
            f"{prog}: WARNING: listening on {args.bind}, beyond this machine; anyone who "
            "reaches the port can drive the robot and read every participant's history "
            "(--auth: each page logs in)",
            file=sys.stderr,
        )
    if args.public and tls is None:
        print(
            f"{prog}: WARNING: plain HTTP on {args.bind}: what the pages send and show, "
            "passwords included, crosses the network readable (--https DIR)",
            file=sys.stderr,
        )
    logins = None
    if getattr(args, "auth", None):  # the secure profile: the pages' server logs in as itself
        from pathlib import Path

        from services.access import PAGES_USER

        args.auth_as = args.auth_as or PAGES_USER
        logins = Path(args.auth)  # and each page logs in by the same users file
    with zenoh.open(zenoh_config(args, connect=DEFAULT_CONNECT)) as zsession:
        try:
            wait_for_services(zsession, timeout=args.timeout)
        except ProtocolError as error:
            print(f"{prog}: {error.message} (start them with `assist up`)", file=sys.stderr)
            return 2
        study = study_of(zsession) if study_of is not None else None
        try:
            asyncio.run(serve(zsession, args.bind, args.port, ready, store, study, logins, tls))
        except OSError as error:
            print(f"{prog}: cannot listen on {args.bind}:{args.port}: {error}", file=sys.stderr)
            return 1
        except KeyboardInterrupt:
            print(f"{prog}: stopped", file=sys.stderr)
    return 0
