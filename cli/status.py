"""assist status: which services are alive, their sessions and counters.

assist status
assist status --json -m client -e tcp/10.0.0.5:7447
"""

from __future__ import annotations

import argparse
import json
import time

from cli.args import number
from services.bus import add_zenoh_flags
from services.registry import SERVICE_NAMES

NAME = "status"
HELP = "list the live services and their counters"
DESCRIPTION = (
    "Ask the liveliness tokens which services are alive, and each service's stats "
    "queryable for its sessions and counters."
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_zenoh_flags(parser)
    parser.add_argument(
        "--timeout", type=number(0.0, strict=True), default=1.0, help="seconds to wait (1)"
    )
    parser.add_argument("--json", action="store_true", help="print one JSON object")


def run(args: argparse.Namespace) -> int:
    import zenoh

    from protocols import keys
    from protocols.messages import STATS
    from protocols.schema import ProtocolError
    from services.bus import DEFAULT_CONNECT, alive_services, query, zenoh_config

    with zenoh.open(zenoh_config(args, connect=DEFAULT_CONNECT)) as zsession:
        time.sleep(0.2)  # let the connections come up
        alive = alive_services(zsession, timeout=args.timeout)
        report = {}
        for service in sorted(alive):
            try:
                stats = query(zsession, keys.stats_key(service), b"", STATS, args.timeout)
            except ProtocolError:
                stats = None
            report[service] = {"instances": sorted(alive[service]), "stats": stats}
    if args.json:
        print(json.dumps(report))
    elif not report:
        print("no service is alive (are they running? try `assist up`)")
        return 1
    else:
        for service, entry in report.items():
            stats = entry["stats"] or {}
            sessions = stats.get("sessions", [])
            counters = ", ".join(f"{k}={v}" for k, v in sorted(stats.get("counters", {}).items()))
            print(f"{service:<12} {', '.join(entry['instances'])}")
            print(f"             sessions: {len(sessions)} {' '.join(sessions)}")
            print(f"             counters: {counters or '-'}")
        for name in SERVICE_NAMES:
            if name not in report:
                print(f"{name:<12} not alive")
    return 0
