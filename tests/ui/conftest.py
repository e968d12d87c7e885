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


@pytest.fixture(scope="module")
def browser():
    """Headless Chromium for a module's pages (its tests skip where it is not installed)."""
    import shutil

    playwright_api = pytest.importorskip("playwright.sync_api")
    chromium_path = shutil.which("chromium") or shutil.which("chromium-browser")
    if chromium_path is None:
        pytest.skip("no chromium (apt-get install chromium)")
    with playwright_api.sync_playwright() as driver:
        chromium = driver.chromium.launch(executable_path=chromium_path, args=["--no-sandbox"])
        yield chromium
        chromium.close()
