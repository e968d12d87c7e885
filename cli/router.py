"""assist router: a Zenoh router (a Python session in router mode), until Ctrl-C.

assist router -l tcp/10.0.0.5:7447
"""

from __future__ import annotations

import argparse
import time

from services.bus import add_zenoh_flags

NAME = "router"
HELP = "run a Zenoh router (a Python session in router mode)"
DESCRIPTION = (
    "Route between services and clients in client mode, or between hosts. Listens on "
    "tcp/127.0.0.1:7447 unless -l says otherwise."
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_zenoh_flags(parser)


def run(args: argparse.Namespace) -> int:
    import zenoh

    from services.bus import ROUTER_ENDPOINT, zenoh_config
    from services.supervisor import install_stop_signals

    install_stop_signals()
    config = zenoh_config(args, listen=[ROUTER_ENDPOINT], mode="router")
    try:
        with zenoh.open(config):
            where = ", ".join(args.listen or [ROUTER_ENDPOINT])
            print(f"router listening on {where} (Ctrl-C stops)", flush=True)
            while True:
                time.sleep(0.5)
    except KeyboardInterrupt:
        pass
    return 0
