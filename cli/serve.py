"""assist serve: one service in the foreground, until Ctrl-C.

assist serve robot -l tcp/127.0.0.1:7451
assist serve goal-learner --db /var/lib/assist/assist.db
"""

from __future__ import annotations

import argparse
import contextlib
import logging
import os
import sys
import threading

from services.bus import add_zenoh_flags
from services.registry import SERVICES

NAME = "serve"
HELP = "run one service in the foreground"
DESCRIPTION = (
    "Run one service in this process until Ctrl-C (`assist up` starts them all). Listens on "
    "the service's loopback endpoint unless -l says otherwise."
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    services = parser.add_subparsers(dest="service", required=True, metavar="SERVICE")
    for spec in SERVICES:
        sub = services.add_parser(
            spec.name,
            help=spec.summary,
            description=f"The {spec.name} service: {spec.summary}. Listens on "
            f"{spec.endpoint()} unless -l says otherwise.",
        )
        for flag in spec.flags:
            sub.add_argument(flag.name, default=flag.default, help=flag.help)
        add_zenoh_flags(sub)


def run(args: argparse.Namespace) -> int:
    from services.bus import zenoh_config
    from services.registry import serve, spec_of
    from services.supervisor import install_stop_signals

    stop = threading.Event()
    install_stop_signals(stop)
    return_freed_memory()
    spec = spec_of(args.service)
    config = zenoh_config(args, listen=[spec.endpoint()])
    flags = {flag.dest: getattr(args, flag.dest) for flag in spec.flags}
    code = 1
    try:
        serve(spec.name, config, stop=stop, **flags)
        code = 0
    except KeyboardInterrupt:
        code = 0
    except SystemExit as exc:
        code = exc.code if isinstance(exc.code, int) else 1
    except BaseException:
        logging.getLogger("assist.serve").exception("service=%s failed", spec.name)
    finally:
        exit_now(code)
    return code


def return_freed_memory() -> None:
    """glibc keeps the memory of large freed buffers (a hostile megabyte, a demo) in the heap,
    raising its mmap threshold with each one, so a service's resident memory only grows: fix
    the threshold, so buffers over 128 KiB are mapped and given back when freed, and trim
    the heap's top above 1 MiB. Elsewhere than glibc, nothing is changed."""
    import ctypes

    try:
        libc = ctypes.CDLL("libc.so.6")
    except OSError:
        return
    m_trim_threshold, m_mmap_threshold = -1, -3  # glibc's mallopt parameters
    libc.mallopt(m_mmap_threshold, 128 * 1024)
    libc.mallopt(m_trim_threshold, 1024 * 1024)


def exit_now(code: int) -> None:
    """End the process once the service has closed (its Zenoh session, its store): skip the
    interpreter's teardown of torch, cvxpy and pybullet (0.15-0.3 s a service, more on a
    busy host), which keeps nothing safe that close() has not already."""
    logging.shutdown()
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(Exception):
            stream.flush()
    os._exit(code)
