"""A participant's study in a real browser (headless Chromium, Playwright) on `assist ui`'s
server with a study, and the shared services: the consent, two trials with their targets
told, a questionnaire, and the records they leave."""

from __future__ import annotations

import asyncio
import threading

import pytest

from study.protocol import parse
from study.records import StudyRecords
from tests.ui.test_browser import Page, pytestmark  # noqa: F401 (its marks: slow, skips)
from ui.server import serve
from ui.study_page import StudyHost

PROTOCOL = {
    "name": "two-trials",
    "title": "Two ways to help",
    "consent": "You will steer a robot arm. You may stop at any time.",
    "factors": {"mode": {"levels": ["timid", "aggressive"]}},
    "phase": [
        {
            "name": "main",
            "seeds": [3],
            "timeout_s": 60.0,
            "order": "fixed",
            "questionnaire": ["preference", "tlx"],
        }
    ],
}


WATCHING = {
    "name": "watching",
    "title": "Where is the robot reaching?",
    "consent": "You will watch a robot arm move. You may stop at any time.",
    "factors": {"motion": {"levels": ["legible", "predictable"], "assignment": "between"}},
    "phase": [
        {"name": "learn", "task": "guess", "factors": [], "seeds": [0], "queries": 2},
        {"name": "test", "task": "probe", "factors": [], "seeds": [7]},
    ],
}


@pytest.fixture
def study(zsession_module, tmp_path, request):
    """`assist ui` with the study (PROTOCOL, or the test's parameter), on port 0 in a
    thread; its host and address."""
    records = StudyRecords(tmp_path / "study.db")
    protocol = parse(getattr(request, "param", PROTOCOL))
    host = StudyHost(zsession_module, protocol, records)
    loop = asyncio.new_event_loop()
    ready = threading.Event()
    where: list[str] = []

    def announce(address: str) -> None:
        where.append(address)
        ready.set()

    task = loop.create_task(serve(zsession_module, "127.0.0.1", 0, announce, None, host))
    thread = threading.Thread(target=loop.run_until_complete, args=(task,), daemon=True)
    thread.start()
    assert ready.wait(20), "assist ui did not start"
    yield host, where[0]
    loop.call_soon_threadsafe(task.cancel)
    thread.join(10)
    records.close()


def _step(page: Page, step: str, place: int | None = None) -> None:
    where = "" if place is None else f" && window.assistPage.study.place === {place}"
    page.wait(f"window.assistPage.study && window.assistPage.study.step === '{step}'{where}")


def test_a_participant_consents_does_two_trials_and_answers_the_questions(browser, study):
    host, url = study
    pid, _ = host.enrol()
    page = Page(browser, f"{url}?user={pid}")
    try:
        _step(page, "consent")
        assert "stop at any time" in page.read("document.getElementById('study-step').textContent")
        page.page.click("#study-go")
        targets = []
        for place in (0, 1):
            _step(page, "trial", place)
            page.page.click("#study-go")
            page.wait("window.assistPage.session !== null && window.assistPage.states > 5")
            target = page.read("window.assistPage.trial.target")
            told = page.read("document.getElementById('target').textContent")
            assert f"object {target + 1}" in told  # the page's objects are numbered from 1
            targets.append(target)
            page.page.keyboard.down("w")
            page.page.wait_for_timeout(400)
            page.page.keyboard.up("w")
            page.page.wait_for_timeout(200)
            page.page.keyboard.press(" ")
        _step(page, "questionnaire")
        page.page.select_option(
            "fieldset[data-instrument=preference] select", "the second way the robot helped"
        )
        for instrument in ("preference", "tlx"):
            page.page.click(f"fieldset[data-instrument={instrument}] button")
            page.wait(f"!document.querySelector('fieldset[data-instrument={instrument}]')")
        _step(page, "done")
        assert page.errors == []
    finally:
        page.page.close()
    records = host.records
    (participant,) = records.participants("two-trials")
    assert participant["id"] == pid and participant["consented_at"] is not None
    trials = records.trials(pid)
    assert [t["conditions"]["mode"] for t in trials] == ["timid", "aggressive"]
    assert [t["target"] for t in trials] == targets
    assert all(t["demo_id"] and t["outcome"] == "closed" and t["ticks"] > 0 for t in trials)
    answers = {a["instrument"]: a["answer"] for a in records.answers(pid)}
    assert answers["preference"]["preferred"] == "aggressive"  # the second way met
    assert answers["preference"]["order"] == ["timid", "aggressive"]
    assert set(answers["tlx"]) == {
        "mental",
        "physical",
        "temporal",
        "performance",
        "effort",
        "frustration",
    }


@pytest.mark.parametrize("study", [WATCHING], indirect=True)
def test_a_participant_guesses_then_stops_a_probe_when_sure(browser, study):
    """A guess trial's snippets played on the page and answered, then a probe watched until
    'Stop, I know': the records hold the guesses' count and the probe's target, answer and
    press time; the page never shows the probe's goal before the answer."""
    host, url = study
    pid, _ = host.enrol()
    page = Page(browser, f"{url}?user={pid}")
    try:
        _step(page, "consent")
        page.page.click("#study-go")
        _step(page, "trial", 0)
        page.page.click("#study-go")
        for answered in (0, 1):
            page.wait(
                f"window.assistPage.guesses === {answered} && "
                "!document.getElementById('not-sure').disabled",
                timeout_s=90,
            )
            page.page.click("#goal-buttons button >> nth=0")
        _step(page, "trial", 1)
        page.page.click("#study-go")
        page.wait("!document.getElementById('stop-know').classList.contains('hidden')")
        assert page.read("window.assistPage.trial.target") is None
        page.page.wait_for_timeout(700)
        page.page.click("#stop-know")
        page.wait("!document.getElementById('not-sure').disabled")
        page.page.click("#goal-buttons button >> nth=1")
        _step(page, "done")
        assert page.errors == []
    finally:
        page.page.close()
    guess, probe = host.records.trials(pid)
    assert (guess["task"], guess["answers"], guess["observer_version"]) == ("guess", 2, 2)
    assert probe["task"] == "probe" and probe["conditions"]["motion"] == "legible"
    assert probe["at_goal"] == 1 and probe["success"] == (probe["target"] == 1)
    assert 0.3 < probe["time_s"] < probe["duration_s"]  # stopped before the motion's end
    assert probe["observer_version"] == 2  # made for the model the guesses made
