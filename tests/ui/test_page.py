"""`assist ui`'s websocket as a forger would use it: every refusal names what was wrong, on
the page, as the wire would; nothing reaches another user's keys. Real services, a real
Zenoh session, a real aiohttp server on a bound port."""

from __future__ import annotations

import asyncio
import json
import os

import pytest
from aiohttp.test_utils import TestClient, TestServer

from protocols.ui import DEFAULT_CAMERA, MAX_FRAME_BYTES
from services.store import Store
from ui.server import UiServer, check_bind


async def _next(ws, want, timeout: float = 30.0) -> dict:
    """The next message from the server for which `want(message)` holds."""
    deadline = asyncio.get_running_loop().time() + timeout
    while True:
        left = deadline - asyncio.get_running_loop().time()
        message = json.loads((await ws.receive(timeout=max(left, 0.01))).data)
        if want(message):
            return message


def _reply(request_id: int):
    return lambda m: m["schema"] == "ui.reply/1" and m["id"] == request_id


def _event(topic: str):
    return lambda m: m["schema"] == "ui.event/1" and m["topic"] == topic


def _run(zsession, script, study=None) -> None:
    async def main():
        server = UiServer(zsession, study=study)
        async with TestServer(server.app) as http, TestClient(http) as client:
            await script(client, server)

    asyncio.run(main())


async def _participant(client, user: str):
    ws = await client.ws_connect("/ws")
    await ws.send_str(json.dumps({"schema": "ui.hello/1", "role": "participant", "user": user}))
    welcome = await _next(ws, _event("welcome"))
    assert welcome["body"]["user"] == user
    return ws


async def _put(ws, body) -> None:
    await ws.send_str(json.dumps({"schema": "ui.request/1", "id": 0, "body": body}))


async def _request(ws, request_id: int, body) -> dict:
    await ws.send_str(json.dumps({"schema": "ui.request/1", "id": request_id, "body": body}))
    return await _next(ws, _reply(request_id))


def test_a_page_binds_to_one_user_once_and_refuses_before_its_hello(zsession):
    async def script(client, server):
        ws = await client.ws_connect("/ws")
        refused = await _request(ws, 0, {"schema": "assist.session.end/1"})
        assert not refused["ok"] and refused["body"]["code"] == "wrong_schema"
        assert (await _next(ws, _event("error")))["body"] == refused["body"]  # shown too
        await ws.send_str('{"schema":"ui.hello/1","role":"participant","user":"a b"}')
        error = await _next(ws, _event("error"))
        assert error["body"]["code"] == "bad_key"
        await ws.send_str('{"schema":"ui.hello/1","role":"participant","user":"ui-carol"}')
        await _next(ws, _event("welcome"))
        await ws.send_str('{"schema":"ui.hello/1","role":"participant","user":"ui-alice"}')
        error = await _next(ws, _event("error"))
        assert error["body"]["code"] == "wrong_schema" and "fixed" in error["body"]["message"]
        assert [p.user for p in server.pages] == ["ui-carol"]

    _run(zsession, script)


def test_forged_frames_are_refused_with_the_reason_and_the_session_goes_on(zsession):
    async def script(client, server):
        ws = await _participant(client, "ui-dave")
        started = await _request(ws, 0, {"schema": "assist.session.start/1", "seed": 1})
        assert started["ok"], started
        assert started["body"]["camera"]["fov"] > 0
        session = started["body"]["session"]
        # a NaN twist: JSON has no NaN, so the frame is refused before anything is sent
        await ws.send_str(
            '{"schema":"ui.request/1","id":1,"body":{"schema":"assist.input/1","linear":[NaN,0,0]}}'
        )
        assert (await _next(ws, _event("error")))["body"]["code"] == "not_finite"
        # another user's session: a page cannot name a user, so the field is unknown
        forged = {"schema": "assist.input/1", "linear": [0.1, 0, 0], "user": "ui-alice"}
        await _put(ws, forged)  # an input is a put: a refusal comes back as an error event
        refused = await _next(ws, _event("error"))
        assert refused["body"]["code"] == "wrong_schema" and "user" in refused["body"]["message"]
        # a wire message a page has no business sending
        command = {"schema": "assist.command/1", "episode": 0, "tick": 0, "twist": [0] * 6}
        assert (await _request(ws, 3, command))["body"]["code"] == "wrong_schema"
        assert (await _next(ws, _event("error")))["body"]["code"] == "wrong_schema"  # shown
        # past the robot's input range: refused, not clamped
        await _put(ws, {"schema": "assist.input/1", "linear": [5.0, 0, 0]})
        assert (await _next(ws, _event("error")))["body"]["code"] == "out_of_range"
        # an oversized frame
        await ws.send_str(json.dumps({"pad": "x" * (MAX_FRAME_BYTES + 10)}))
        oversized = await _next(ws, _event("error"))
        assert oversized["body"]["code"] == "out_of_range"
        # a guess for a snippet not shown: no guessing session on this page
        guess = {"schema": "assist.guess/1", "query": 7, "goal": 0}
        assert (await _request(ws, 5, guess))["body"]["code"] == "unknown_session"
        # and the page still drives its own session
        move = json.dumps(
            {
                "schema": "ui.request/1",
                "id": 6,
                "body": {"schema": "assist.input/1", "linear": [0.1, 0, 0]},
            }
        )
        for _ in range(40):
            await ws.send_str(move)
            await asyncio.sleep(0.01)
        belief = await _next(ws, _event("belief"))
        assert belief["body"]["episode"] == 0
        start = started["body"]["state"]["position"][0]
        await _next(ws, lambda m: _event("state")(m) and m["body"]["position"][0] > start + 0.01)
        assert server.pages and next(iter(server.pages)).drive.session == session
        ended = await _request(ws, 7, {"schema": "assist.session.end/1"})
        assert ended["ok"] and ended["body"]["session"] == session

    _run(zsession, script)


def test_input_after_the_episode_is_over_comes_back_as_the_services_own_error(zsession):
    async def script(client, server):
        ws = await _participant(client, "ui-erin")
        assert (await _request(ws, 0, {"schema": "assist.session.start/1"}))["ok"]
        move = {"schema": "assist.input/1", "linear": [0.1, 0, 0]}
        close = {"schema": "assist.input/1", "linear": [0, 0, 0], "close": True}
        for body in [move] * 10 + [close]:  # an episode with no input before its close has no demo
            await ws.send_str(json.dumps({"schema": "ui.request/1", "id": 1, "body": body}))
            await asyncio.sleep(0.01)
        demo = await _next(ws, _event("demo"))
        assert demo["body"]["outcome"] == "closed" and "position" not in demo["body"]
        late = {"schema": "assist.input/1", "linear": [0.1, 0, 0]}
        await ws.send_str(json.dumps({"schema": "ui.request/1", "id": 2, "body": late}))
        error = await _next(ws, _event("error"))
        assert error["body"]["code"] == "episode_over" and error["body"]["service"] == "assist"
        # the page's camera is kept with the session's record and with its demo
        for _ in range(100):
            with Store(os.environ["ASSIST_DB"]) as store:
                demos = store.demos("ui-erin", columns=False) if "ui-erin" in store.users() else []
                sessions = store.sessions("ui-erin") if demos else []
            if demos:
                break
            await asyncio.sleep(0.1)
        assert demos and demos[0]["camera"] == DEFAULT_CAMERA
        assert sessions and sessions[0]["camera"] == DEFAULT_CAMERA

    _run(zsession, script)


def test_the_experimenter_assigns_a_session_that_the_participants_page_is_told_of(zsession):
    async def script(client, server):
        participant = await _participant(client, "ui-frank")
        experimenter = await client.ws_connect("/ws")
        await experimenter.send_str('{"schema":"ui.hello/1","role":"experimenter"}')
        await _next(experimenter, _event("welcome"))
        assign = {"schema": "ui.assign/1", "user": "ui-frank", "seed": 3, "episodes": 2}
        reply = await _request(experimenter, 0, assign)
        assert reply["ok"] and reply["body"]["pages"] == 1
        told = await _next(participant, _event("assignment"))
        assert told["body"]["seed"] == 3 and told["body"]["task"] == "drive"
        status = await _request(experimenter, 1, {"schema": "ui.status/1"})
        assert {"robot", "assist"} <= status["body"]["services"].keys()
        assert {"user": "ui-frank", "session": None} in status["body"]["pages"]
        history = await _request(experimenter, 2, {"schema": "ui.history/1", "user": "ui-frank"})
        assert history["ok"] and history["body"]["models"] == []
        bad = await _request(experimenter, 3, {"schema": "ui.assign/1", "user": "../x"})
        assert bad["body"]["code"] == "bad_key"
        camera = {"position": [1, 0, 1], "target": [0, 0, 0], "fov": 120.0}  # at the bound
        at = {"schema": "ui.assign/1", "user": "ui-frank", "queries": 200, "camera": camera}
        assert (await _request(experimenter, 4, at))["ok"]
        for past in ({"queries": 201}, {"camera": {**camera, "fov": 120.5}}, {"episodes": 0}):
            refused = await _request(experimenter, 5, {**at, **past})
            assert refused["body"]["code"] == "out_of_range", past
        assert server.assignments["ui-frank"]["queries"] == 200  # the refused ones changed nothing

    _run(zsession, script)


@pytest.mark.parametrize("host", ["0.0.0.0", "192.0.2.1", "::"])
def test_a_bind_beyond_loopback_needs_public(host):
    with pytest.raises(ValueError, match="--public"):
        check_bind(host, public=False)
    check_bind(host, public=True)
    check_bind("127.0.0.1", public=False)


def test_assist_ui_refuses_a_public_bind_without_public_and_says_why():
    import subprocess
    import sys

    run = subprocess.run(
        [sys.executable, "-m", "cli", "ui", "--bind", "0.0.0.0"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert run.returncode == 2 and "--public" in run.stderr


def test_a_study_page_runs_only_its_trials_and_refuses_what_is_not_asked(zsession, tmp_path):
    """A participant's study page: consent before anything; no session of its own; no
    answer where none is asked; a bad answer refused with what is wrong; another user's
    page is not in the study."""
    from study.protocol import parse
    from study.records import StudyRecords
    from tests.ui.test_study_page import PROTOCOL
    from ui.study_page import StudyHost

    records = StudyRecords(tmp_path / "study.db")
    host = StudyHost(zsession, parse(PROTOCOL), records)
    pid, _ = host.enrol()

    async def script(client, server):
        ws = await client.ws_connect("/ws")
        hello = {"schema": "ui.hello/1", "role": "participant", "user": pid}
        await ws.send_str(json.dumps(hello))
        welcome = await _next(ws, _event("welcome"))
        assert welcome["body"]["study"]["step"] == "consent"
        early = await _request(ws, 1, {"schema": "ui.study.next/1"})
        assert early["body"]["code"] == "out_of_range" and "consent" in early["body"]["message"]
        start = {"schema": "assist.session.start/1", "seed": 1}
        own = await _request(ws, 2, start)
        assert own["body"]["code"] == "wrong_schema"  # a study page starts no session
        answer = {"schema": "ui.study.answer/1", "instrument": "tlx", "answer": {}}
        assert (await _request(ws, 3, answer))["body"]["code"] == "out_of_range"
        consented = await _request(ws, 4, {"schema": "ui.study.consent/1"})
        assert consented["ok"] and consented["body"]["step"] == "trial"
        started = await _request(ws, 5, {"schema": "ui.study.next/1"})
        assert started["ok"], started
        assert started["body"]["trial"]["target"] is not None  # told
        again = await _request(ws, 6, {"schema": "ui.study.next/1"})
        assert again["body"]["code"] == "out_of_range"  # one trial at a time
        # a second tab of the participant shares their place: no second trial at once
        tab = await client.ws_connect("/ws")
        await tab.send_str(json.dumps(hello))
        shared = await _next(tab, _event("welcome"))
        assert shared["body"]["study"]["step"] == "running"
        assert (await _request(tab, 1, {"schema": "ui.study.next/1"}))["body"]["code"] == (
            "out_of_range"
        )
        await tab.close()
        await asyncio.sleep(0.5)  # its page closed; the trial it did not run goes on
        await _put(ws, {"schema": "assist.input/1", "linear": [0, 0, 0], "close": True})
        after = await _next(ws, _event("study"))  # closed before any input: recorded at once
        assert after["body"]["step"] == "trial" and after["body"]["place"] == 1
        other = await _participant(client, "ui-not-in-it")  # a page of no study
        plain = await _request(other, 1, start)
        assert plain["ok"]
        await _request(other, 2, {"schema": "assist.session.end/1"})
        # the experimenter enrols the next participant and sees where each one is
        lab = await client.ws_connect("/ws")
        await lab.send_str(json.dumps({"schema": "ui.hello/1", "role": "experimenter"}))
        await _next(lab, _event("welcome"))
        enrolled = await _request(lab, 1, {"schema": "ui.study.enrol/1"})
        new = enrolled["body"]["enrolled"]
        assert new["number"] == 1 and new["path"] == f"/?user={new['participant']}"
        listed = await _request(lab, 2, {"schema": "ui.study.participants/1"})
        steps = {p["participant"]: p["step"] for p in listed["body"]["participants"]}
        assert steps == {pid: "trials", new["participant"]: "consent"}

    _run(zsession, script, study=host)
    assert records.participant(pid)["consented_at"] is not None
    (trial,) = records.trials(pid)
    assert trial["outcome"] == "no_input" and trial["demo_id"] is None
    records.close()


def test_without_a_study_the_experimenter_is_told_how_to_load_one(zsession):
    async def script(client, server):
        lab = await client.ws_connect("/ws")
        await lab.send_str(json.dumps({"schema": "ui.hello/1", "role": "experimenter"}))
        await _next(lab, _event("welcome"))
        refused = await _request(lab, 1, {"schema": "ui.study.enrol/1"})
        assert refused["body"]["code"] == "unavailable" and "--study" in refused["body"]["message"]

    _run(zsession, script)
