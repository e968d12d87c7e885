"""The pages in a real browser: Debian's headless Chromium driven by Playwright, on `assist
ui`'s server (a bound port) and the shared services. Skipped, with the reason, only where
the browser or the pages' scripts are not installed (scripts/setup.sh installs both).

ASSIST_UI_SCREENSHOTS=DIR keeps the drive, guess, feedback and experimenter screenshots
there (scripts/ui-screenshots.sh: docs/img/)."""

from __future__ import annotations

import asyncio
import io
import os
import shutil
import threading
from pathlib import Path

import numpy as np
import pytest

from protocols.ui import DEFAULT_CAMERA
from services.store import Store
from tests.services.test_eval import AXIS, store_of
from ui.server import serve, vendor_missing

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
pytestmark = pytest.mark.slow
if CHROMIUM is None:
    pytestmark = [pytestmark, pytest.mark.skip(reason="no chromium (apt-get install chromium)")]
elif vendor_missing():
    pytestmark = [pytestmark, pytest.mark.skip(reason="no npm packages: bash scripts/setup.sh")]

playwright_api = pytest.importorskip("playwright.sync_api", reason="playwright is not installed")


@pytest.fixture(scope="module")
def url(zsession_module):
    """`assist ui` on port 0 in a thread of this process, for the module's tests, scoring
    from the services' store."""
    loop = asyncio.new_event_loop()
    ready = threading.Event()
    where: list[str] = []

    def announce(address: str) -> None:
        where.append(address)
        ready.set()

    store = Path(os.environ["ASSIST_DB"])
    task = loop.create_task(serve(zsession_module, "127.0.0.1", 0, announce, store))
    thread = threading.Thread(target=loop.run_until_complete, args=(task,), daemon=True)
    thread.start()
    assert ready.wait(20), "assist ui did not start"
    yield where[0]
    loop.call_soon_threadsafe(task.cancel)
    thread.join(10)


@pytest.fixture
def open_page(browser, url):
    """Pages of one test, at paths of the server; closed when the test ends, so that their
    sessions end before the server's."""
    pages: list[Page] = []

    def open_one(path: str) -> Page:
        pages.append(Page(browser, url + path))
        return pages[-1]

    yield open_one
    for page in pages:
        page.page.close()


class Page:
    """A browser page with every console error and uncaught exception it had."""

    def __init__(self, browser, address: str, accept_certificates: bool = False):
        """`accept_certificates`: a certificate this browser cannot check (the lab CA's,
        not installed in it) is taken."""
        self.page = browser.new_page(
            viewport={"width": 1200, "height": 760}, ignore_https_errors=accept_certificates
        )
        self.errors: list[str] = []
        self.page.on("console", lambda m: m.type == "error" and self.errors.append(m.text))
        self.page.on("pageerror", lambda e: self.errors.append(str(e)))
        self.page.goto(address)

    def wait(self, expression: str, timeout_s: float = 30.0):
        try:
            return self.page.wait_for_function(expression, timeout=timeout_s * 1000)
        except playwright_api.TimeoutError:
            shown = self.page.evaluate("document.getElementById('errors').textContent")
            raise AssertionError(f"{expression} never held; the page shows {shown!r}") from None

    def read(self, expression: str):
        return self.page.evaluate(expression)

    def shot(self, name: str, full_page: bool = False) -> bytes:
        image = self.page.screenshot(full_page=full_page)
        keep = os.environ.get("ASSIST_UI_SCREENSHOTS")
        if keep:
            os.makedirs(keep, exist_ok=True)
            with open(os.path.join(keep, f"ui-{name}.png"), "wb") as out:
                out.write(image)
        return image


def _start(page: Page) -> None:
    page.wait("!document.getElementById('start').disabled")
    page.page.click("#start")


def _assign(open_page, user: str, **fields: str) -> Page:
    """The experimenter's page, with `user`'s next session set up through its form."""
    experimenter = open_page("experimenter")
    experimenter.wait("window.assistPage.status !== null")
    form = experimenter.page
    form.fill("#assign input[name=user]", user)
    for name, value in fields.items():
        if form.locator(f"#assign select[name={name}]").count():
            form.select_option(f"#assign select[name={name}]", value)
        else:
            form.fill(f"#assign input[name={name}]", value)
    form.click("#assign button[type=submit]")
    experimenter.wait("window.assistPage.assigned !== null")
    return experimenter


def _pixels(png: bytes) -> np.ndarray:
    from PIL import Image

    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB"), dtype=int)


STEER = """async ([objectIndex]) => {
  // the worked example of docs/protocol.md, through the page's own socket: to a grasp
  const p = window.assistPage, grasp = p.scene.objects[objectIndex].grasps[0].position;
  for (let i = 0; i < 1500; i++) {
    const hand = p.state.position, offset = grasp.map((g, k) => g - hand[k]);
    const dist = Math.hypot(...offset);
    if (dist < 0.008) break;
    const speed = Math.min(0.1, 3 * dist);
    p.send(JSON.stringify({schema: "assist.input/1", linear: offset.map((o) => speed * o / dist)}));
    await new Promise((done) => setTimeout(done, 10));
  }
  p.send(JSON.stringify({schema: "assist.input/1", linear: [0, 0, 0], close: true}));
}"""


def _straight_down_object(scene: dict) -> int:
    """An object whose first grasp needs the start's hand turned least (within 15 degrees,
    what counts as at the goal), so steering the position alone reaches it."""

    def turn(obj) -> float:
        w = abs(float(np.dot(obj["grasps"][0]["orientation"], scene["start_orientation"])))
        return 2 * np.degrees(np.arccos(min(1.0, w)))

    return int(np.argmin([turn(o) for o in scene["objects"]]))


def test_the_participant_drives_and_reads_feedback(open_page):
    page = open_page("?user=ui-page-ann")
    _start(page)
    page.wait("window.assistPage.session !== null && window.assistPage.states > 10")
    page.wait("window.assistPage.view.robot !== null")  # its meshes loaded
    page.page.wait_for_timeout(300)
    # the 3D view draws the arm: hiding it changes the pixels where it stands
    with_arm = _pixels(page.shot("drive"))
    page.read("window.assistPage.view.robot.visible = false; window.assistPage.view.redraw()")
    page.page.wait_for_timeout(300)
    without_arm = _pixels(page.page.screenshot())
    page.read("window.assistPage.view.robot.visible = true; window.assistPage.view.redraw()")
    changed = np.abs(with_arm - without_arm).sum(axis=2) > 30
    assert changed.sum() > 2000, "the arm is not drawn"
    # a held key moves the hand in the robot's published state
    before = page.read("window.assistPage.state.position")
    page.page.keyboard.down("w")
    page.page.wait_for_timeout(800)
    page.page.keyboard.up("w")
    page.wait(f"window.assistPage.state.position[0] > {before[0] + 0.04}", timeout_s=10)
    page.wait("window.assistPage.belief !== null")
    # the belief as bars for every object, or nothing, on request; sparse again
    page.page.select_option("#belief-mode", "bars")
    bars = "document.querySelectorAll('#bars .bar').length"
    page.wait(f"{bars} === window.assistPage.scene.objects.length")
    page.wait("document.getElementById('belief').textContent === ''")
    page.page.select_option("#belief-mode", "none")
    page.wait(f"{bars} === 0")
    page.page.select_option("#belief-mode", "sparse")
    page.wait("document.getElementById('belief').textContent.includes('sure')")
    # on to a goal: the episode's feedback chart appears
    target = _straight_down_object(page.read("window.assistPage.scene"))
    page.page.evaluate(STEER, [target])
    page.wait("window.assistPage.feedback >= 1", timeout_s=30)
    assert page.read("!document.getElementById('feedback').classList.contains('hidden')")
    assert page.read("document.getElementById('tip').textContent.length > 0")
    page.shot("feedback")
    assert page.errors == []


def test_the_experimenter_sets_up_a_session_the_participant_then_drives(open_page):
    experimenter = _assign(open_page, "ui-page-ben", seed="5", difficulty="hard")
    assert {"robot", "assist"} <= set(experimenter.read("window.assistPage.status.services"))
    participant = open_page("?user=ui-page-ben")
    _start(participant)
    participant.wait("window.assistPage.session !== null")
    scene = participant.read("window.assistPage.scene")
    assert (scene["seed"], scene["difficulty"]) == (5, "hard")
    before = participant.read("window.assistPage.state.position")
    participant.page.keyboard.down("r")
    participant.page.wait_for_timeout(1000)
    participant.page.keyboard.up("r")
    participant.wait(f"window.assistPage.state.position[2] > {before[2] + 0.04}", timeout_s=10)
    experimenter.wait("window.assistPage.status.pages.some((p) => p.session !== null)")
    # a participant's scores, as `assist eval` gives them: demos put in the store by hand
    store_of(os.environ["ASSIST_DB"], 4, {1: AXIS}, user="ui-page-dan")
    experimenter.page.fill("#scores input[name=user]", "ui-page-dan")
    experimenter.page.click("#scores button[type=submit]")
    experimenter.wait("window.assistPage.scores !== null", timeout_s=120)
    assert experimenter.read("window.assistPage.scores.scored")
    assert experimenter.read("document.querySelectorAll('#scores-view tbody tr').length") >= 4
    experimenter.shot("experimenter", full_page=True)
    assert experimenter.errors == [] and participant.errors == []


def test_a_guess_reaches_the_legibility_service_with_the_pages_camera(open_page):
    _assign(open_page, "ui-page-cat", task="guess", queries="2")
    page = open_page("?user=ui-page-cat")
    _start(page)
    # no answer is possible until the motion has played: then one button per object
    page.wait("!document.getElementById('not-sure').disabled", timeout_s=90)
    assert page.read("document.querySelectorAll('#goal-buttons button').length") >= 2
    page.shot("guess")
    # a guess for a snippet not shown is refused by the legibility service, shown on the page
    page.read('window.assistPage.send(\'{"schema":"assist.guess/1","query":999,"goal":0}\')')
    page.wait("document.getElementById('errors').textContent.includes('unknown_query')")
    page.page.click("#goal-buttons button >> nth=1")
    page.wait("window.assistPage.guesses >= 1")
    page.wait("!document.getElementById('not-sure').disabled", timeout_s=30)
    page.page.click("#not-sure")
    page.wait("window.assistPage.guesses >= 2")
    with Store(os.environ["ASSIST_DB"]) as store:
        guesses = store.guesses("ui-page-cat")
    assert [g["answer"] for g in guesses][:1] == [1]
    assert all(g["query"]["camera"] == DEFAULT_CAMERA for g in guesses)
    assert page.errors == []


def test_a_forged_frame_is_refused_and_shown_on_the_page(open_page):
    page = open_page("?user=ui-page-dan")
    _start(page)
    page.wait("window.assistPage.session !== null")
    page.read(
        'window.assistPage.send(\'{"schema":"assist.input/1","linear":[0.1,0,0],'
        '"user":"ui-page-ann"}\')'
    )
    page.wait("document.getElementById('errors').textContent.includes('wrong_schema')")
    assert "user" in page.read("document.getElementById('errors').textContent")
