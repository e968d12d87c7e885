"""The browser pages under the secure profile (docs/security.md): a router enforcing the users
file's access control, the services logged in as theirs, the pages' server as its own, over
HTTPS with `assist certs --pages`' certificate; a participant's page logs in with her
password (a wrong one is refused and she may try again), then drives a session through the
router; the experimenter's page logs in too."""

from __future__ import annotations

import asyncio
import threading

import pytest
import zenoh

from services.access import (
    EXPERIMENTER_USER,
    PAGES_USER,
    add_user,
    authenticate,
    router_config,
    services_password,
)
from services.bus import zenoh_config
from services.certs import CA_CERT, PAGES, issue, pages_tls
from services.ports import reserve_ports
from services.registry import SERVICE_NAMES
from services.supervisor import Supervisor
from tests.ui.test_browser import Page, pytestmark  # noqa: F401 (its marks: slow, skips)
from ui.server import serve


@pytest.fixture(scope="module")
def secure_url(tmp_path_factory):
    folder = tmp_path_factory.mktemp("secure")
    users = folder / "users"
    passwords = {name: add_user(users, name) for name in ("alice", EXPERIMENTER_USER)}
    services_password(users)
    pages = services_password(users, PAGES_USER)
    issue(folder / "tls", PAGES, ["127.0.0.1"])
    with reserve_ports(1) as ports:
        endpoint = ports.endpoints()[0]
        router = zenoh.open(router_config(users, [endpoint], list(SERVICE_NAMES)))
        supervisor = Supervisor(
            endpoints={},
            mode="client",
            connect=[endpoint],
            auth=str(users),
            extra={"goal-learner": ["--db", str(folder / "assist.db")]},
            log_path=folder / "services.log",
        )
        with supervisor:
            supervisor.wait_ready()
            config = zenoh_config(connect=[endpoint], mode="client")
            authenticate(config, PAGES_USER, pages)
            with zenoh.open(config) as zsession:
                loop = asyncio.new_event_loop()
                ready = threading.Event()
                where: list[str] = []

                def announce(address: str) -> None:
                    where.append(address)
                    ready.set()

                task = loop.create_task(
                    serve(
                        zsession,
                        "127.0.0.1",
                        0,
                        announce,
                        None,
                        None,
                        users,
                        pages_tls(folder / "tls"),
                    )
                )
                thread = threading.Thread(target=loop.run_until_complete, args=(task,))
                thread.daemon = True
                thread.start()
                assert ready.wait(20), "assist ui did not start"
                yield where[0], passwords, folder / "tls" / CA_CERT
                loop.call_soon_threadsafe(task.cancel)
                thread.join(10)
        router.close()


def test_a_participant_logs_in_on_her_page_and_drives_through_the_secure_router(
    browser, secure_url
):
    url, passwords, _ = secure_url
    page = Page(browser, f"{url}?user=alice", accept_certificates=True)
    try:
        page.wait("!document.getElementById('login').classList.contains('hidden')")
        page.page.fill("#password", "not her password")
        page.page.click("#log-in")
        page.wait("document.getElementById('connection').textContent === 'wrong password'")
        page.page.fill("#password", passwords["alice"])
        page.page.click("#log-in")
        page.wait("document.getElementById('login').classList.contains('hidden')")
        page.wait("!document.getElementById('start').disabled")
        page.page.click("#start")
        page.wait("window.assistPage.session !== null && window.assistPage.states > 10", 60)
        page.page.keyboard.down("w")
        page.page.wait_for_timeout(500)
        page.page.keyboard.up("w")
        page.wait("window.assistPage.belief !== null")
        assert [e for e in page.errors if "unknown_user" not in e] == []
    finally:
        page.page.close()


def test_the_experimenters_page_logs_in_and_reads_the_status(browser, secure_url):
    url, passwords, _ = secure_url
    page = Page(browser, f"{url}experimenter", accept_certificates=True)
    try:
        page.wait("!document.getElementById('login').classList.contains('hidden')")
        page.page.fill("#password", passwords[EXPERIMENTER_USER])
        page.page.click("#log-in")
        page.wait("window.assistPage.status !== null", 30)
        assert "robot" in page.read("JSON.stringify(window.assistPage.status)")
    finally:
        page.page.close()


def test_the_pages_are_https_checked_by_the_lab_ca_and_refused_without_it(secure_url):
    import ssl
    import urllib.error
    import urllib.request

    url, _, ca = secure_url
    assert url.startswith("https://")
    trusted = ssl.create_default_context(cafile=str(ca))
    with urllib.request.urlopen(url + "health", timeout=10, context=trusted) as reply:
        assert reply.status == 200
    with pytest.raises(urllib.error.URLError) as info:
        urllib.request.urlopen(url + "health", timeout=10, context=ssl.create_default_context())
    assert isinstance(info.value.reason, ssl.SSLCertVerificationError)
    with pytest.raises((urllib.error.URLError, ConnectionError)):  # plain HTTP: no page
        urllib.request.urlopen(url.replace("https://", "http://") + "health", timeout=10)
