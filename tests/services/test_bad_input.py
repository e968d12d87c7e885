"""A client written from docs/protocol.md alone, sending what it should and what it should
not: every refusal gets its documented code from every service, nothing escapes into the
log unescaped, a normal session ends without an error, and the session's record is kept."""

from __future__ import annotations

import os
import time

import numpy as np
import pytest

from clients.runner import SessionRunner
from clients.session import SessionClient
from protocols import keys
from protocols.messages import DEMO, ERROR, SESSION_STARTED, STATE, STATS, SessionOptions
from protocols.schema import ProtocolError, dumps
from protocols.teleop import UserInput
from services.bus import query
from services.store import Store
from tests.services.conftest import Inbox

DEEP = b"[" * 3_000 + b"]" * 3_000  # past the parser's depth, within every size limit
HUGE = b'{"schema": "assist.input/1", "linear": [0, 0, 0], "tick": ' + b"7" * 5000 + b"}"
TWICE = b'{"schema": "assist.input/1", "linear": [0, 0, 0], "linear": [0.9, 0, 0]}'
FLOAT_TICK = b'{"schema": "assist.input/1", "linear": [0, 0, 0], "tick": 2.0}'
BAD = [(DEEP, "malformed_json"), (HUGE, "malformed_json"), (TWICE, "malformed_json")]


def forward(x: float = 0.02) -> UserInput:
    return UserInput(np.array([x, 0.0, 0.0]), np.zeros(3))


def codes_from(inbox: Inbox, service: str, count: int) -> list[str]:
    got: list[str] = []

    def take(payload: bytes):
        error = ERROR.parse(payload)
        if error["service"] == service:
            got.append(error["code"])
        return len(got) >= count

    inbox.wait(take, timeout=10)
    return got


def test_malformed_payloads_get_their_code_from_every_service(zsession):
    client = SessionClient.start(zsession, "tess", SessionOptions(seed=1))
    errors = Inbox(zsession, client.keys["error"])
    try:
        for payload, _ in [*BAD, (FLOAT_TICK, "wrong_schema")]:
            zsession.put(client.keys["input"], payload)
        assert codes_from(errors, "assist", 4) == [c for _, c in BAD] + ["wrong_schema"]
        for payload, _ in BAD:
            zsession.put(client.keys["command"], payload)
        assert codes_from(errors, "robot", 3) == [c for _, c in BAD]
        for key in (
            keys.start_key("tess"),
            keys.robot_key("tess", client.session, "reset"),
            keys.learner_demo_key("tess", client.session),
        ):
            for payload, code in BAD:
                with pytest.raises(ProtocolError) as info:
                    query(zsession, key, payload, SESSION_STARTED, timeout=10)
                assert info.value.code == code, key
        # every service still serves
        client.send(forward())
        for service in ("robot", "assist", "goal-learner"):
            stats = query(zsession, keys.stats_key(service), b"", STATS)
            assert stats["counters"].get("refused.malformed_json", 0) >= 3, service
            assert "refused.internal" not in stats["counters"], service
    finally:
        errors.close()
        client.end()
        client.close()


def test_an_empty_payload_where_a_message_is_required_is_refused(zsession):
    client = SessionClient.start(zsession, "uma", SessionOptions(seed=1))
    try:
        for key in (keys.start_key("uma"), client.keys["episode"], client.keys["end"]):
            with pytest.raises(ProtocolError) as info:
                query(zsession, key, b"", SESSION_STARTED)
            assert info.value.code == "malformed_json", key
    finally:
        client.end()
        client.close()


def test_a_bad_hindsight_spec_is_refused_out_of_range_and_a_good_one_assists(zsession):
    for spec in ("hindsight:2", "hindsight:yield", "hindsight:0.5:1"):
        with pytest.raises(ProtocolError) as info:
            SessionClient.start(zsession, "val", SessionOptions(arbitration=spec))
        assert info.value.code == "out_of_range" and "hindsight" in info.value.message, spec
    client = SessionClient.start(zsession, "val", SessionOptions(arbitration="hindsight:0.5"))
    try:
        assert client.started["arbitration"] == "hindsight:0.5"
        with pytest.raises(ProtocolError) as info:  # nor for the next episode
            query(
                zsession,
                client.keys["episode"],
                dumps({"schema": "assist.episode.start/1", "arbitration": "hindsight:-1"}),
                SESSION_STARTED,
            )
        assert info.value.code == "out_of_range"
    finally:
        client.end()
        client.close()


def test_more_goals_than_the_kind_of_scene_holds_is_refused_at_once(zsession):
    started = time.monotonic()
    with pytest.raises(ProtocolError) as info:
        SessionClient.start(zsession, "vic", SessionOptions(difficulty="wall", min_goals=6))
    assert info.value.code == "out_of_range" and "at most 5" in info.value.message
    assert time.monotonic() - started < 5.0  # refused, not searched for
    with pytest.raises(ProtocolError) as info:
        SessionClient.start(zsession, "vic", SessionOptions(min_goals=12))
    assert info.value.code == "out_of_range"  # past the schema's own bound


def test_an_input_for_a_tick_far_ahead_is_refused_and_the_session_goes_on(zsession):
    states = Inbox(zsession, "assist/v1/walt/*/state")
    client = SessionClient.start(zsession, "walt", SessionOptions(clock="sim"))
    errors = Inbox(zsession, client.keys["error"])
    try:
        client.send(forward(), tick=50)
        error = errors.wait(lambda p: (e := ERROR.parse(p))["code"] == "out_of_order" and e)
        assert error is not None and "tick 50" in error["message"]
        client.send(forward(), tick=1)  # the next tick's: held until its state comes
        client.send(forward(), tick=0)
        assert states.wait(lambda p: STATE.parse(p)["tick"] == 2) is not None
    finally:
        for inbox in (states, errors):
            inbox.close()
        client.end()
        client.close()


class Steady:
    """A user who moves forward for a few ticks, then closes the gripper."""

    def __init__(self, ticks: int):
        self.left = ticks

    def act(self, seen):
        self.left -= 1
        return UserInput.still(close=True) if self.left < 0 else forward()


def test_a_normal_session_publishes_no_empty_demo_and_gets_no_error(zsession):
    demos = Inbox(zsession, "assist/v1/xena/*/demo")
    errors = Inbox(zsession, "assist/v1/xena/*/error")
    runner = SessionRunner(zsession, "xena", SessionOptions(clock="sim"))
    try:
        runner.play(Steady(5), max_ticks=100)
        assert demos.wait(lambda p: DEMO.parse(p)) is not None
        runner.next_episode()  # and end at once: an episode of no tick
    finally:
        runner.end()
    time.sleep(1.0)
    assert len(demos.items) == 1 and DEMO.parse(demos.items[0])["ticks"] == 5
    assert not errors.items, [ERROR.parse(e) for e in errors.items]
    for inbox in (demos, errors):
        inbox.close()


def test_every_session_is_recorded_in_the_store(zsession):
    options = SessionOptions(seed=3, difficulty="wall", arbitration="aggressive", clock="sim")
    runner = SessionRunner(zsession, "yara", options)
    try:
        runner.play(Steady(3), max_ticks=100)
        runner.next_episode()
    finally:
        runner.end()
    deadline = time.monotonic() + 10
    with Store(os.environ["ASSIST_DB"]) as store:
        while time.monotonic() < deadline:
            rows = store.sessions("yara") if "yara" in store.users() else []
            if rows and rows[0]["outcome"] == "ended":
                break
            time.sleep(0.1)
    (row,) = rows
    assert row["session"] == runner.client.session and row["policy"] == "straight"
    assert (row["seed"], row["difficulty"], row["arbitration"]) == (3, "wall", "aggressive")
    assert row["episodes"] == 2 and row["started_at"] < row["ended_at"]
    assert row["scene"] == runner.client.started["scene"]


def test_untrusted_names_are_logged_escaped(zsession, services):
    forged = "assist/v1/eve\nFORGED LINE\x1b[31m/s1/input"
    zsession.put(forged, dumps({"schema": "assist.input/1", "linear": [0, 0, 0]}))
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline:
        log = services.log_path.read_text(errors="replace")
        if "FORGED LINE" in log:
            break
        time.sleep(0.1)
    assert "eve\\nFORGED LINE\\x1b[31m" in log
    assert not any(line.startswith("FORGED") for line in log.splitlines())
    assert "\x1b" not in log


def test_the_order_fields_and_the_learner_key_refuse_what_is_out_of_bounds(zsession):
    """seq and after at and past their bounds; a demo delivered on another user's key, or
    with a NaN: each its documented code, and the store keeps nothing of them."""
    demos: list[bytes] = []
    client = SessionClient.start(
        zsession, "wes", SessionOptions(seed=1), subscriptions={"demo": demos.append}
    )
    errors = Inbox(zsession, client.keys["error"])
    try:
        bounds = ((-1, "out_of_range"), (1.5, "wrong_schema"), ("3", "wrong_schema"))
        for seq, _ in bounds:
            body = {"schema": "assist.input/1", "linear": [0, 0, 0], "seq": seq}
            zsession.put(client.keys["input"], dumps(body))
        assert codes_from(errors, "assist", 3) == [code for _, code in bounds]
        for _ in range(20):  # seq 0 first: at the bound, taken
            client.send(forward())
            time.sleep(0.01)
        with pytest.raises(ProtocolError) as info:
            query(
                zsession,
                client.keys["episode"],
                dumps({"schema": "assist.episode.start/1", "after": -1}),
                SESSION_STARTED,
            )
        assert info.value.code == "out_of_range"
        client.send(UserInput.still(close=True))
        client.next_episode()
        deadline = time.monotonic() + 10
        while not demos and time.monotonic() < deadline:
            time.sleep(0.05)
        demo = DEMO.parse(demos[0])

        def stored() -> list[str]:
            with Store(os.environ["ASSIST_DB"]) as store:
                users = store.users()
                return [d["demo_id"] for d in store.demos("wes")] if "wes" in users else []

        while demo["demo_id"] not in stored() and time.monotonic() < deadline:
            time.sleep(0.05)  # delivered by the assist service, acknowledged
        assert stored() == [demo["demo_id"]]
        others = keys.learner_demo_key("not-wes", client.session)  # the body says wes
        nan = demos[0].replace(b'"alpha":[', b'"alpha":[NaN,', 1)
        for key, payload, code in (
            (others, demos[0], "wrong_schema"),
            (keys.learner_demo_key("wes", client.session), nan, "not_finite"),
            (keys.learner_demo_key("wes", client.session), b"{}", "wrong_schema"),
        ):
            with pytest.raises(ProtocolError) as info:
                query(zsession, key, payload, SESSION_STARTED, timeout=10)
            assert info.value.code == code, (key, info.value)
        assert stored() == [demo["demo_id"]]  # nothing of them stored
        with Store(os.environ["ASSIST_DB"]) as store:
            assert "not-wes" not in store.users()
    finally:
        errors.close()
        client.end()
        client.close()


def test_a_trial_the_scene_cannot_run_is_refused_out_of_range_and_the_session_goes_on(zsession):
    bad = [
        ({"target": 99}, "out_of_range", "target 99"),
        ({"target": 0, "wrong": {"goal": 0}}, "out_of_range", "must differ"),
        ({"target": 0, "wrong": {"goal": 99}}, "out_of_range", "wrong goal 99"),
        ({"target": 0, "wrong": {"goal": 1, "bias": 1e9}}, "out_of_range", "bias"),
        ({"target": 0, "wrong": {"goal": 1, "until": 0}}, "out_of_range", "until"),
        ({"target": -1}, "out_of_range", "target"),
        ({"target": 0, "wrong": {"goal": 1, "extra": 1}}, "wrong_schema", "extra"),
        ({"wrong": {"goal": 1}}, "wrong_schema", "target"),
    ]
    for trial, code, says in bad:  # at the start
        with pytest.raises(ProtocolError) as info:
            SessionClient.start(zsession, "wendy", SessionOptions(seed=2, trial=trial))
        assert info.value.code == code and says in info.value.message, trial
    client = SessionClient.start(zsession, "wendy", SessionOptions(seed=2, trial={"target": 1}))
    try:
        for trial, code, says in bad:  # and for the next episode
            body = {"schema": "assist.episode.start/1", "trial": trial}
            with pytest.raises(ProtocolError) as info:
                query(zsession, client.keys["episode"], dumps(body), SESSION_STARTED)
            assert info.value.code == code and says in info.value.message, trial
        assert client.episode == 0  # nothing began
        reply = client.next_episode(trial={"target": 2, "wrong": {"goal": 0}})
        assert reply["episode"] == 1
    finally:
        client.end()
        client.close()


def test_a_user_past_their_sessions_quota_is_refused_and_others_are_not(zsession):
    from services.assist import MAX_SESSIONS, MAX_SESSIONS_PER_USER, check_quota

    held = [
        SessionClient.start(zsession, "quinn", SessionOptions(session=f"q{i}", clock="sim"))
        for i in range(MAX_SESSIONS_PER_USER)
    ]
    try:
        with pytest.raises(ProtocolError) as info:
            SessionClient.start(zsession, "quinn", SessionOptions(session="one-more", clock="sim"))
        assert info.value.code == "over_quota" and "end one" in info.value.message
        other = SessionClient.start(zsession, "ruth", SessionOptions(clock="sim"))
        other.end()
        held.pop().end()  # one ended: room for another
        held.append(SessionClient.start(zsession, "quinn", SessionOptions(clock="sim")))
    finally:
        for client in held:
            client.end()
    everyone = [(f"u{i}", "s") for i in range(MAX_SESSIONS)]
    with pytest.raises(ProtocolError) as info:
        check_quota(everyone, "new-user")
    assert info.value.code == "over_quota"


def test_a_payload_past_its_messages_size_limit_is_refused_unread(zsession):
    from protocols.schema import MAX_BYTES

    client = SessionClient.start(zsession, "vera", SessionOptions(seed=1))
    errors = Inbox(zsession, client.keys["error"])
    try:
        big = b'{"schema": "assist.input/1", "x": "' + b"a" * 1_000_000 + b'"}'
        zsession.put(client.keys["input"], big)
        assert codes_from(errors, "assist", 1) == ["out_of_range"]
        with pytest.raises(ProtocolError) as info:
            query(zsession, keys.start_key("vera"), big, SESSION_STARTED, timeout=10)
        assert info.value.code == "out_of_range" and "more than its" in info.value.message
        assert MAX_BYTES["assist.demo/1"] >= 30_000_000  # a long demo still goes through
    finally:
        errors.close()
        client.end()
        client.close()


def test_a_flood_of_inputs_past_the_rate_quota_is_refused_and_the_session_goes_on(zsession):
    from services.assist_session import INPUT_BURST

    client = SessionClient.start(zsession, "wade", SessionOptions(seed=1, clock="real"))
    errors = Inbox(zsession, client.keys["error"])
    try:
        body = dumps({"schema": "assist.input/1", "linear": [0, 0, 0]})
        for _ in range(INPUT_BURST * 3):  # at once: far past the burst
            zsession.put(client.keys["input"], body)
        assert errors.wait(lambda p: ERROR.parse(p)["code"] == "over_quota")
        stats = query(zsession, keys.stats_key("assist"), b"", STATS)
        assert stats["counters"].get("refused.over_quota", 0) > 0
        time.sleep(0.6)  # the bucket fills again: the session goes on
        beliefs = Inbox(zsession, client.keys["belief"])
        client.send(forward())  # taken again
        assert beliefs.wait(lambda p: True)
        beliefs.close()
    finally:
        errors.close()
        client.end()
        client.close()


def test_a_robot_past_its_memory_quota_opens_no_world_and_the_start_says_so(tmp_path):
    import zenoh

    from services.bus import zenoh_config
    from services.supervisor import Supervisor

    supervisor = Supervisor.on_free_ports(
        extra={"robot": ["--max-memory-mb", "1"], "goal-learner": ["--db", str(tmp_path / "a.db")]},
        log_path=tmp_path / "services.log",
    )
    with supervisor:
        supervisor.wait_ready()
        with zenoh.open(zenoh_config(connect=supervisor.client_endpoints())) as zs:
            with pytest.raises(ProtocolError) as info:
                SessionClient.start(zs, "xena", SessionOptions(clock="sim"))
            assert info.value.code == "over_quota" and "MB" in info.value.message
