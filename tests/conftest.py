import os
import shutil
import tempfile

import numpy as np
import pytest
import zenoh

from services.bus import zenoh_config
from services.supervisor import Supervisor

_STORE_DIR: str | None = None


def pytest_configure(config):
    """Every service a test starts writes its store under a temporary folder, never into
    the user's own ~/.local/share/assist, and builds its scenes' pools there, never reading
    the user's ~/.cache/assist (a test of a build must see one); the folder goes when the
    run ends."""
    global _STORE_DIR
    _STORE_DIR = tempfile.mkdtemp(prefix="assist-test-")
    os.environ["ASSIST_DB"] = os.path.join(_STORE_DIR, "assist.db")
    os.environ["ASSIST_POOLS"] = os.path.join(_STORE_DIR, "pools")


def pytest_unconfigure(config):
    if _STORE_DIR is not None:
        shutil.rmtree(_STORE_DIR, ignore_errors=True)


def pytest_collection_modifyitems(items):
    """Modules with slow end-to-end tests first, so that worker processes do not end the
    run waiting on one of them started last (the order within a module is kept)."""
    slow = {item.module.__name__ for item in items if item.get_closest_marker("slow")}
    items.sort(key=lambda item: item.module.__name__ not in slow)


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(12345)


@pytest.fixture(scope="session")
def services(tmp_path_factory):
    """One set of services for every test that needs running ones (each test its own
    user names, so they stay apart)."""
    log = tmp_path_factory.mktemp("services") / "services.log"
    supervisor = Supervisor.on_free_ports(log_path=log)
    supervisor.start()
    try:
        supervisor.wait_ready()
        yield supervisor
    finally:
        supervisor.stop()


@pytest.fixture
def zsession(services):
    """A session of the test's own on the shared services, once it sees every service's
    token (declared last, so their keys are routed to it: a query sent from a session
    just opened may otherwise find no route, and get no answer)."""
    from clients.session import wait_for_services

    with zenoh.open(zenoh_config(connect=services.client_endpoints())) as zsession:
        wait_for_services(zsession, timeout=30.0, names=services.services)
        yield zsession
