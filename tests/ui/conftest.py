import pytest
import zenoh

from services.bus import zenoh_config


@pytest.fixture(scope="module")
def zsession_module(services):
    """One Zenoh session on the shared services for a module's UI server."""
    from clients.session import wait_for_services

    with zenoh.open(zenoh_config(connect=services.client_endpoints())) as zsession:
        wait_for_services(zsession, timeout=30.0, names=services.services)
        yield zsession
