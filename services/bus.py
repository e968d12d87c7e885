"""The bus as every program uses it: the standard Zenoh flags (as in zenoh-python's
examples), the Config they build, where the services listen by default, who is alive, and
a query answered by one validated reply. Clients and services alike use this module (and
nothing else of services/ is for clients).

Multicast scouting is off unless a config file (-c) turns it on: on a shared network it
would join other people's peers. A dropped link is tried again within 250 ms (CONNECT_RETRY),
unless the config file says otherwise. Without -l, a service listens only where it is told to by
its caller (loopback by default), never on every interface.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from protocols import keys
from protocols.schema import ERROR_CODES, ProtocolError, Schema, loads
from services.registry import SERVICES

QUERY_TIMEOUT_S = 30.0
# How often a peer (or a client) tries an endpoint of connect/endpoints again when it is not
# there, at start and after the link dropped: 100 ms, then 150, 225, and every 250 ms.
# Zenoh's own default (1 s, doubling up to 4 s) left a client's link to a restarted robot
# service, and so its state stream, 1.2-2 s behind its session's resumption.
CONNECT_RETRY = "{period_init_ms: 100, period_max_ms: 250, period_increase_factor: 1.5}"

# Every session's own settings where no config file is given: multicast scouting would join
# other people's sessions on a shared network.
OWN_SETTINGS = {"scouting/multicast/enabled": "false"}
# And where clients log in (the secure profile, its router, deploy/): no shared memory. With
# it, a sender on this host puts any message past 3 KiB in a 16 MiB pool of its own that the
# receiving service maps (+22 MB resident in each, measured), and can go on writing a buffer
# the service is reading. On one trusted machine it stays on: states pass 3 KiB, and over
# shared memory the command p99 at 4 sessions was 2.0-2.2 ms against 3.5-4.2 without.
LOGGED_IN_SETTINGS = {"transport/shared_memory/enabled": "false"}

ROUTER_ENDPOINT = "tcp/127.0.0.1:7447"
DEFAULT_ENDPOINTS = {spec.name: spec.endpoint() for spec in SERVICES}
DEFAULT_CONNECT = tuple(DEFAULT_ENDPOINTS.values())


def add_zenoh_flags(parser: argparse.ArgumentParser) -> None:
    group = parser.add_argument_group("zenoh")
    group.add_argument(
        "-m", "--mode", choices=("peer", "client", "router"), help="zenoh mode (default peer)"
    )
    group.add_argument(
        "-e",
        "--connect",
        action="append",
        default=[],
        metavar="ENDPOINT",
        help="endpoint to connect to, e.g. tcp/127.0.0.1:7447 (repeatable)",
    )
    group.add_argument(
        "-l",
        "--listen",
        action="append",
        default=[],
        metavar="ENDPOINT",
        help="endpoint to listen on, e.g. tcp/127.0.0.1:7451 (repeatable)",
    )
    group.add_argument("-c", "--config", metavar="FILE", help="zenoh config file (json5)")
    group.add_argument(
        "--no-multicast-scouting",
        action="store_true",
        help="disable multicast scouting (already off unless a -c config turns it on)",
    )
    group.add_argument(
        "--auth",
        metavar="FILE",
        help="log in to a secure router (docs/security.md) with a name:password from FILE: "
        "the users file, or a file of one user's own line",
    )
    group.add_argument(
        "--tls",
        metavar="DIR",
        help="TLS from assist certs' folder: a router's certificate, or the lab's CA that a "
        "client checks the router by (for tls/ endpoints)",
    )
    group.add_argument(
        "--auth-as",
        metavar="NAME",
        help="the name in --auth to log in as (default: the file's one line, else --user, "
        "else the services')",
    )
    group.add_argument(
        "--cfg",
        action="append",
        default=[],
        metavar="KEY:VALUE",
        help="set a zenoh config key to a JSON5 value, e.g. --cfg 'scouting/delay:0'",
    )


def zenoh_config(
    args: argparse.Namespace | None = None,
    listen: list[str] | tuple[str, ...] = (),
    connect: list[str] | tuple[str, ...] = (),
    mode: str = "peer",
    auth: str | None = None,
):
    """A zenoh.Config from the flags; `listen`/`connect`/`mode` are the caller's defaults,
    used where the flags say nothing, and `auth` a file to log in by (--auth's, as the
    services where it names nobody else). The connect retry schedule is CONNECT_RETRY unless
    the config file sets `connect/retry` (or --cfg does)."""
    import zenoh

    if args is not None and args.config:
        path = Path(args.config)
        if not path.is_file():
            raise ValueError(f"zenoh config {path} does not exist")
        config = zenoh.Config.from_file(str(path))
    else:
        config = zenoh.Config()
        for key, value in OWN_SETTINGS.items():
            config.insert_json5(key, value)
    if config.get_json("connect/retry") == "null":
        config.insert_json5("connect/retry", CONNECT_RETRY)
    mode = (args.mode if args is not None and args.mode else None) or mode
    config.insert_json5("mode", json.dumps(mode))
    connect = (args.connect if args is not None and args.connect else None) or list(connect)
    listen = (args.listen if args is not None and args.listen else None) or list(listen)
    if mode == "client":
        listen = []
    if connect:
        config.insert_json5("connect/endpoints", json.dumps(list(connect)))
    if listen:
        config.insert_json5("listen/endpoints", json.dumps(list(listen)))
    elif mode != "client" and (args is None or not args.config):
        config.insert_json5("listen/endpoints", json.dumps([]))
    if args is not None:
        if args.no_multicast_scouting:
            config.insert_json5("scouting/multicast/enabled", "false")
        for item in args.cfg:
            key, sep, value = item.partition(":")
            if not sep or not key:
                raise ValueError(f"--cfg wants KEY:VALUE, got {item!r}")
            try:
                config.insert_json5(key, value)
            except Exception as exc:
                raise ValueError(f"--cfg {item!r}: {exc}") from None
    tls = getattr(args, "tls", None) if args is not None else None
    if tls:
        from services.certs import tls_link

        link = tls_link(Path(tls), router=mode == "router")
        config.insert_json5("transport/link/tls", json.dumps(link))
    auth = (getattr(args, "auth", None) if args is not None else None) or auth
    if auth:
        from services.access import login

        name = getattr(args, "auth_as", None) or getattr(args, "user", None)
        login(config, Path(auth), name if isinstance(name, str) else None)
        for key, value in LOGGED_IN_SETTINGS.items():
            config.insert_json5(key, value)
    return config


def plain_tcp_beyond_loopback(endpoints: list[str]) -> list[str]:
    """The endpoints that would carry plain TCP beyond this host."""
    out = []
    for endpoint in endpoints:
        scheme, _, address = endpoint.partition("/")
        host = address.rsplit(":", 1)[0].strip("[]")
        if scheme == "tcp" and host not in ("127.0.0.1", "localhost", "::1"):
            out.append(endpoint)
    return out


def flags_from_args(args: argparse.Namespace) -> list[str]:
    """The zenoh flags again, as arguments for a child process (without -m, -e and -l,
    which the supervisor sets per service)."""
    out = []
    if args.config:
        out += ["-c", args.config]
    if args.no_multicast_scouting:
        out.append("--no-multicast-scouting")
    if args.auth:
        out += ["--auth", args.auth]
    if getattr(args, "tls", None):
        out += ["--tls", args.tls]
    for item in args.cfg:
        out += ["--cfg", item]
    return out


def alive_services(zsession, timeout: float = 1.0) -> dict[str, list[str]]:
    """Service name -> live instances, from the liveliness tokens."""
    alive: dict[str, list[str]] = {}
    for reply in zsession.liveliness().get(keys.every_alive(), timeout=timeout):
        if reply.ok is None:
            continue
        try:
            service, instance = keys.parse_alive_key(str(reply.ok.key_expr))
        except ProtocolError:
            continue  # a token of something else under the prefix
        alive.setdefault(service, []).append(instance)
    return alive


def query(zsession, key: str, payload: bytes, schema: Schema, timeout: float = QUERY_TIMEOUT_S):
    """One answer to a query, validated; an error reply comes back as its ProtocolError,
    and no answer at all (none in time, or the answering service went away) as
    `unavailable`."""
    started = time.monotonic()
    for reply in zsession.get(key, payload=payload, timeout=timeout):
        if reply.ok is not None:
            return schema.parse(reply.ok.payload.to_bytes())
        raw = reply.err.payload.to_bytes()
        try:
            error = loads(raw)
        except ProtocolError:  # Zenoh's own error reply ("Timeout"), not a service's
            text = raw[:80].decode("utf-8", "replace")
            raise ProtocolError("unavailable", f"no answer on {key}: {text!r}") from None
        if isinstance(error, dict) and error.get("code") in ERROR_CODES:
            raise ProtocolError(error["code"], str(error.get("message", "")))
        raise ProtocolError("internal", f"error reply: {error!r:.200}")
    if time.monotonic() - started < 0.9 * timeout:  # ended early, and with no reply
        raise ProtocolError("unavailable", f"no answer on {key}: no service took it, or it left")
    raise ProtocolError("unavailable", f"no answer on {key} within {timeout:.0f} s")
