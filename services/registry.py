"""The services, one entry each. `assist up`, `assist serve`, `assist status`, the default
endpoints (services/bus.py) and the deploy units (deploy/, held to this by a test)
follow from it: adding a service is adding an entry here and writing its module, which has
`serve(config, stop, **flags)`.
"""

from __future__ import annotations

import importlib
import threading
from dataclasses import dataclass


@dataclass(frozen=True)
class Flag:
    """A flag of a service's own (`assist serve NAME FLAG`, and `assist up` passes it on)."""

    name: str  # e.g. "--db"
    help: str
    default: str | None = None

    @property
    def dest(self) -> str:
        return self.name.lstrip("-").replace("-", "_")


@dataclass(frozen=True)
class ServiceSpec:
    name: str
    module: str  # where serve() is
    port: int  # the default loopback port it listens on
    summary: str
    flags: tuple[Flag, ...] = ()
    for_sessions: bool = True  # a session needs it (clients wait for it to be alive)

    def endpoint(self, host: str = "127.0.0.1") -> str:
        return f"tcp/{host}:{self.port}"


DB_FLAG = Flag("--db", "the store's SQLite file (else $ASSIST_DB, else ~/.local/share/assist)")

SERVICES: tuple[ServiceSpec, ...] = (
    ServiceSpec(
        "robot",
        "services.robot",
        7451,
        "the PyBullet worlds: one physics client per session, state out, commands in",
        flags=(
            Flag(
                "--users",
                "whose sessions to serve, a Zenoh key chunk (default *, all; 'a$*' users whose "
                "names start with a), so several robot services can share the users",
                default="*",
            ),
            Flag(
                "--max-memory-mb",
                "the resident memory past which the robot opens no new world (8000; a world "
                "is 70-90 MB): a new session is refused with over_quota",
                default="8000",
            ),
        ),
    ),
    ServiceSpec(
        "assist",
        "services.assist",
        7452,
        "sessions, and per input: goal posterior, arbitration, the blended command",
        flags=(
            Flag(
                "--outbox",
                "its outbox of demos not yet stored by a goal-learner, an SQLite file (else "
                "$ASSIST_OUTBOX, else outbox.db beside the default store)",
            ),
        ),
    ),
    ServiceSpec(
        "goal-learner",
        "services.goal_learner",
        7453,
        "each user's cost weights from their demos; the store of demos, models and sessions",
        flags=(DB_FLAG,),
        for_sessions=False,
    ),
    ServiceSpec(
        "legibility",
        "services.legibility",
        7454,
        "guessing sessions: how each user reads the robot's motion, and their observer models",
        flags=(
            DB_FLAG,
            Flag(
                "--pools",
                "the folder each scene's query pool is kept in once built (else $ASSIST_POOLS, "
                "else ~/.cache/assist/pools)",
            ),
        ),
        for_sessions=False,
    ),
)
SERVICE_NAMES = tuple(s.name for s in SERVICES)
SESSION_SERVICES = tuple(s.name for s in SERVICES if s.for_sessions)


def spec_of(name: str) -> ServiceSpec:
    for spec in SERVICES:
        if spec.name == name:
            return spec
    raise ValueError(f"unknown service {name!r}; choose one of {', '.join(SERVICE_NAMES)}")


def all_flags() -> tuple[Flag, ...]:
    """Every service's own flags, each once (`assist up` takes them all)."""
    seen: dict[str, Flag] = {}
    for spec in SERVICES:
        for flag in spec.flags:
            seen.setdefault(flag.name, flag)
    return tuple(seen.values())


def serve(name: str, config, stop: threading.Event | None = None, **flags) -> None:
    """Run service `name` in this process until `stop` (or Ctrl-C)."""
    module = importlib.import_module(spec_of(name).module)
    module.serve(config, stop=stop, **flags)
