"""assist certs: a lab's TLS certificates for routers and services across hosts
(services/certs.py, docs/security.md).

assist certs --host lab-router.local --host 10.0.0.5   # the lab's CA (once) and a router's
assist certs --client ui-host                          # a client's own certificate
assist certs --pages lab-pages.local                   # the browser pages' (assist ui --https)
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

NAME = "certs"
HELP = "make the lab's TLS certificate authority and router or client certificates"
DESCRIPTION = (
    "Makes the lab's certificate authority in --dir the first time (ca.pem, and ca.key at "
    "mode 0600: keep it off the hosts), then a router's certificate for every --host it is "
    "reached by (router.pem, router.key), the browser pages' server's for every --pages "
    "name (pages.pem, pages.key: `assist ui --https DIR`), and a certificate for each "
    "--client. A router "
    "listens with `assist router --secure --tls DIR -l tls/HOST:7447`; clients connect with "
    "`-e tls/HOST:7447 --tls DIR` (only ca.pem is needed on them)."
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--dir", type=Path, default=Path.home() / ".config" / "assist" / "tls", help="the folder"
    )
    parser.add_argument(
        "--host",
        action="append",
        default=[],
        metavar="NAME_OR_ADDRESS",
        help="a name or address the router is reached by (repeatable): makes its certificate",
    )
    parser.add_argument(
        "--pages",
        action="append",
        default=[],
        metavar="NAME_OR_ADDRESS",
        help="a name or address browsers reach the pages by (repeatable): makes their certificate",
    )
    parser.add_argument(
        "--client", action="append", default=[], metavar="NAME", help="a client's certificate"
    )


def run(args: argparse.Namespace) -> int:
    from services.certs import CA_CERT, PAGES, ROUTER, authority, issue

    _, _, made = authority(args.dir)
    print(f"{'made' if made else 'kept'} the lab's CA: {args.dir / CA_CERT}")
    if args.host:
        cert, key = issue(args.dir, ROUTER, args.host)
        print(f"router certificate for {', '.join(args.host)}: {cert} (key {key})")
    if args.pages:
        cert, key = issue(args.dir, PAGES, args.pages)
        print(f"pages certificate for {', '.join(args.pages)}: {cert} (key {key})")
    for name in args.client:
        if name in (ROUTER, PAGES, "ca"):
            print(f"assist certs: {name!r} is a name of the folder's own files", file=sys.stderr)
            return 2
        cert, key = issue(args.dir, name, [])
        print(f"client certificate {name}: {cert} (key {key})")
    return 0
