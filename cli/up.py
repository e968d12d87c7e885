"""assist up: every service, each its own process, on loopback peers, until Ctrl-C.

assist up
assist up --db /tmp/assist.db -l tcp/127.0.0.1:8451
assist up --secure       # a secure router; services and clients log in (docs/security.md)
assist up --profile prof # each service's CPU profile, written when they stop
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from cli.args import integer, number
from cli.ui import DEFAULT_PORT as UI_PORT
from services.bus import add_zenoh_flags
from services.registry import SERVICES, all_flags

NAME = "up"
HELP = "start every service, each its own process, until Ctrl-C"
DESCRIPTION = (
    f"Start the {', '.join(s.name for s in SERVICES)} services as processes on loopback peers "
    "(no router needed), wait until all are live, print where they listen. Ctrl-C stops all "
    "of them within 2 s. -l gives the services' endpoints in that order; a missing one takes "
    "the next port. It refuses to start on ports already in use, saying what holds them. A service "
    "that dies is restarted; one that dies at start 3 times in a row is given up, and "
    "`assist up` exits 1 with the reason. A service's own flags go to that service. --ui also "
    "serves the browser pages (assist ui) on loopback and prints their URL. --secure starts "
    "a secure router instead (on -l's first endpoint, else tcp/127.0.0.1:7447), the services "
    "as its clients logged in as the services; each user's client logs in with their own "
    "password (assist users) and reaches only their own keys."
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_zenoh_flags(parser)
    parser.add_argument(
        "--timeout", type=number(0.0, strict=True), default=60.0, help="seconds to wait (60)"
    )
    parser.add_argument("--no-restart", action="store_true", help="do not restart a dead service")
    parser.add_argument(
        "--ui",
        action="store_true",
        help="also serve the browser pages (assist ui, on loopback) and print their URL",
    )
    parser.add_argument(
        "--ui-port", type=integer(0, 65535), default=UI_PORT, help=f"their port ({UI_PORT})"
    )
    parser.add_argument(
        "--secure",
        action="store_true",
        help="a secure router: every client logs in, each user reaches only their own keys",
    )
    parser.add_argument(
        "--profile",
        metavar="DIR",
        type=Path,
        help="sample each service's CPU (py-spy, every thread) and write the profiles and "
        "DIR/summary.txt when they stop (docs/performance.md)",
    )
    parser.add_argument(
        "--users-file",
        metavar="FILE",
        help="--secure's users file (else $ASSIST_USERS, else ~/.config/assist/users)",
    )
    for flag in all_flags():
        owners = ", ".join(s.name for s in SERVICES if flag in s.flags)
        parser.add_argument(flag.name, default=flag.default, help=f"{owners}: {flag.help}")


def _service_flags(args: argparse.Namespace) -> dict[str, list[str]]:
    """Each service's own flags, as given."""
    return {
        spec.name: [
            part
            for flag in spec.flags
            if getattr(args, flag.dest) is not None
            for part in (flag.name, getattr(args, flag.dest))
        ]
        for spec in SERVICES
    }


def _endpoints(listen: list[str]) -> dict[str, str]:
    listen = list(listen) or [spec.endpoint() for spec in SERVICES]
    while len(listen) < len(SERVICES):
        host, _, port = listen[-1].rpartition(":")
        listen.append(f"{host}:{int(port) + 1}")
    return {spec.name: endpoint for spec, endpoint in zip(SERVICES, listen, strict=False)}


def run(args: argparse.Namespace) -> int:
    from services.bus import flags_from_args
    from services.supervisor import (
        Supervisor,
        endpoint_in_use,
        install_stop_signals,
        running_at,
    )

    install_stop_signals()
    if args.profile is not None:
        from services.profiling import py_spy

        try:
            py_spy()
        except FileNotFoundError as error:
            print(f"assist up: --profile: {error}", file=sys.stderr)
            return 2
    if args.secure:
        return _secure(args)
    endpoints = _endpoints(args.listen)
    busy = [e for e in endpoints.values() if endpoint_in_use(e)] if args.mode != "client" else []
    if busy:
        print(
            f"assist up: {running_at(busy)}; stop them, or give other ports with -l",
            file=sys.stderr,
        )
        return 1
    supervisor = Supervisor(
        endpoints=endpoints,
        flags=flags_from_args(args),
        mode=args.mode or "peer",
        connect=list(args.connect),
        restart=not args.no_restart,
        verbose=args.verbose,
        extra=_service_flags(args),
        profile=args.profile,
    )
    connect = " ".join(f"-e {e}" for e in supervisor.client_endpoints())
    return _run(
        args,
        supervisor,
        lambda name: supervisor.endpoints.get(name) if supervisor.mode != "client" else "client",
        f"ready: connect clients with {connect}  (Ctrl-C stops all)",
        [],
    )


def _run(args, supervisor, where, ready: str, ui_flags: list[str], router=None) -> int:
    """The services until Ctrl-C (0), or until one is given up or the `router` exits (1):
    each service's line (`where(name)`), then `ready`, then the pages with --ui."""
    ui = None
    try:  # Ctrl-C from here on stops what has started (a repeat is ignored while it does)
        supervisor.start()
        supervisor.wait_ready(timeout=args.timeout)
        for name, proc in supervisor.procs.items():
            print(f"{name:<12} pid {proc.pid:<8} {where(name)}", flush=True)
        print(ready, flush=True)
        if args.ui:
            ui = _start_ui(supervisor.client_endpoints(), args.ui_port, args.db, ui_flags)
        while supervisor.failed is None and (router is None or router.poll() is None):
            if ui is not None and ui.poll() is not None:
                print(f"assist up: assist ui stopped (exit {ui.returncode})", file=sys.stderr)
                ui = None
            time.sleep(0.5)
        why = supervisor.failed or f"the router exited ({router.returncode})"
        print(f"assist up: {why}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("assist up: stopping", file=sys.stderr, flush=True)
    except (TimeoutError, RuntimeError) as exc:
        print(f"assist up: {exc}", file=sys.stderr)
        return 1
    finally:
        if ui is not None:
            _stop_ui(ui)
        supervisor.stop()
    return 0


def _secure(args: argparse.Namespace) -> int:
    """The secure profile: a secure router as a child, the services its clients (logged in
    as the services), the pages' server, with --ui, as itself."""
    import subprocess

    from services.access import PAGES_USER, services_password, users_path
    from services.bus import ROUTER_ENDPOINT, flags_from_args
    from services.supervisor import Supervisor, endpoint_in_use, running_at

    endpoint = (args.listen or [ROUTER_ENDPOINT])[0]
    if endpoint_in_use(endpoint):
        print(
            f"assist up: {running_at([endpoint])}; stop it, or give another with -l",
            file=sys.stderr,
        )
        return 1
    path = users_path(args.users_file)
    services_password(path)  # the services' identity, made before the router reads the file
    services_password(path, PAGES_USER)  # and the pages' server's
    command = [sys.executable, "-m", "cli", "router", "--secure", "--users-file", str(path)]
    router = subprocess.Popen([*command, "-l", endpoint], stdout=subprocess.PIPE, text=True)
    try:
        line = router.stdout.readline() if router.stdout else ""
        if not line:
            print(f"assist up: the router did not start (exit {router.wait()})", file=sys.stderr)
            return 1
        print(line.rstrip(), flush=True)
        supervisor = Supervisor(
            endpoints={},
            flags=flags_from_args(args),
            mode="client",
            connect=[endpoint],
            restart=not args.no_restart,
            verbose=args.verbose,
            extra=_service_flags(args),
            auth=str(path),
            profile=args.profile,
        )
        ready = (
            f"ready (secure): clients log in with -m client -e {endpoint} --auth FILE  "
            "(Ctrl-C stops all)"
        )
        pages = ["-m", "client", "--auth", str(path)]  # they log in by the users file
        return _run(args, supervisor, lambda _: f"client of {endpoint}", ready, pages, router)
    except KeyboardInterrupt:  # before the services started
        return 0
    finally:
        _stop_ui(router)


def _start_ui(endpoints: list[str], port: int, store: str | None, more: list[str] = ()):
    """`assist ui` as a child on the services' endpoints, scoring from their store (the
    default's chosen alike: $ASSIST_DB is inherited); returns once it prints its URL."""
    import subprocess

    command = [sys.executable, "-m", "cli", "ui", "--port", str(port)]
    command += [] if store is None else ["--db", store]
    command += list(more)
    for endpoint in endpoints:
        command += ["-e", endpoint]
    ui = subprocess.Popen(command, stdout=subprocess.PIPE, text=True)
    line = ui.stdout.readline() if ui.stdout else ""
    if not line:
        raise RuntimeError(f"assist ui did not start (exit {ui.wait()})")
    print(line.rstrip(), flush=True)
    return ui


def _stop_ui(ui) -> None:
    """A child (the UI's server, the secure router) stopped as Ctrl-C would."""
    import signal
    import subprocess

    if ui.poll() is None:
        ui.send_signal(signal.SIGINT)
        try:
            ui.wait(5)
        except subprocess.TimeoutExpired:
            ui.kill()
            ui.wait()
