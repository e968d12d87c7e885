"""assist router: a Zenoh router (a Python session in router mode), until Ctrl-C.

assist router -l tcp/10.0.0.5:7447
assist router --secure                 # users log in (assist users), each reaches only their own
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from services.bus import add_zenoh_flags

NAME = "router"
HELP = "run a Zenoh router (a Python session in router mode)"
DESCRIPTION = (
    "Route between services and clients in client mode, or between hosts. Listens on "
    "tcp/127.0.0.1:7447 unless -l says otherwise. --secure: every client logs in with a name "
    "and password from the users file (assist users), and each may reach only their own keys "
    "(the services one identity of their own; docs/security.md)."
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_zenoh_flags(parser)
    parser.add_argument(
        "--secure",
        action="store_true",
        help="authenticate every client by the users file and enforce its access control",
    )
    parser.add_argument(
        "--users-file", metavar="FILE", help="the users file (else $ASSIST_USERS, else ~/.config)"
    )


def run(args: argparse.Namespace) -> int:
    import zenoh

    from services.access import UsersFileError, router_config, users_path
    from services.bus import ROUTER_ENDPOINT, plain_tcp_beyond_loopback, zenoh_config
    from services.registry import SERVICE_NAMES
    from services.supervisor import install_stop_signals

    install_stop_signals()
    listen = args.listen or [ROUTER_ENDPOINT]
    for endpoint in plain_tcp_beyond_loopback(listen):
        print(
            f"assist router: warning: {endpoint} is plain TCP beyond this host: anyone on the "
            "network can read it (use tls/, docs/security.md)",
            file=sys.stderr,
        )
    try:
        if args.secure:
            path = users_path(args.users_file)
            tls = Path(args.tls) if args.tls else None
            config = router_config(path, listen, list(SERVICE_NAMES), tls=tls)
        else:
            config = zenoh_config(args, listen=[ROUTER_ENDPOINT], mode="router")
    except (UsersFileError, FileNotFoundError) as exc:
        print(f"assist router: {exc}", file=sys.stderr)
        return 2
    try:
        with zenoh.open(config):
            secured = f" (secure: the users of {path})" if args.secure else ""
            print(f"router listening on {', '.join(listen)}{secured} (Ctrl-C stops)", flush=True)
            while True:
                time.sleep(0.5)
    except KeyboardInterrupt:
        pass
    return 0
