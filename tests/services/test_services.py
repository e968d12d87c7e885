"""The services as separate processes over real Zenoh on loopback."""

from __future__ import annotations

import os
import threading
import time

import numpy as np
import pytest

from clients.session import SessionClient
from clients.simulated import SimulatedSession
from protocols import keys
from protocols.messages import (
    BELIEF,
    DEMO,
    ERROR,
    SCENE_REPLY,
    SESSION_START,
    SESSION_STARTED,
    STATE,
    STATS,
    SessionOptions,
)
from protocols.schema import ProtocolError, dumps
from protocols.teleop import UserInput
from services.bus import query
from sim.episode import EpisodeSpec
from sim.users import sample_user
from tests.services.conftest import Inbox


def simulated(zsession, user, seed, difficulty, arbitration, clock="sim", policy="straight"):
    options = SessionOptions(
        seed=seed, difficulty=difficulty, arbitration=arbitration, clock=clock, policy=policy
    )
    return SimulatedSession(zsession, user, options)


def move(x: float, y: float = 0.0, z: float = 0.0, close: bool = False) -> UserInput:
    return UserInput(np.array([x, y, z]), np.zeros(3), close)


def error_of(code: str):
    def check(payload: bytes):
        error = ERROR.parse(payload)
        return error if error["code"] == code else None

    return check


def test_a_simulated_session_runs_through_the_services(zsession):
    session = simulated(zsession, "alice", 3, "easy", "timid")
    params = sample_user("direct", np.random.default_rng(0))
    specs = [EpisodeSpec(params, 0, "timid", 11), EpisodeSpec(params, 1, "aggressive", 12)]
    results = session.run(specs)
    assert sorted(session.demos) == [0, 1]
    assert all(r.success for r in results), [d["outcome"] for d in session.demos.values()]
    assert session.demos[1]["arbitration"] == "aggressive"
    assert all(d["user"] == "alice" for d in session.demos.values())
    assert not session.errors  # a normal session: no error the user did not cause


def test_a_late_viewer_gets_the_scene_from_the_robot(zsession):
    client = SessionClient.start(zsession, "oscar", SessionOptions(seed=4))
    try:
        reply = query(zsession, client.keys["scene"], b"", SCENE_REPLY)
        assert reply["scene"] == client.started["scene"]
        with pytest.raises(ProtocolError) as info:
            query(zsession, "assist/v1/oscar/nosuch/scene", b"", SCENE_REPLY)
        assert info.value.code == "unknown_session"
    finally:
        client.end()
        client.close()


def test_the_simulated_clock_is_deterministic(zsession):
    """The same user in the same scene gives the same demo, tick for tick."""
    params = sample_user("axis", np.random.default_rng(1))
    runs = []
    for name in ("carol", "dave"):
        session = simulated(zsession, name, 5, "easy", "aggressive")
        session.run([EpisodeSpec(params, 1, "aggressive", 7)])
        runs.append(session.demos[0])
    assert runs[0]["ticks"] == runs[1]["ticks"]
    assert runs[0]["position"] == runs[1]["position"]


def test_two_users_at_once_stay_separate(zsession):
    params = sample_user("direct", np.random.default_rng(2))
    seen: dict[str, set] = {"erin": set(), "frank": set()}
    results = {}

    def watch(user):
        def on(sample):
            seen[user].add(str(sample.key_expr).split("/")[3])

        return on

    watchers = [zsession.declare_subscriber(f"assist/v1/{u}/*/state", watch(u)) for u in seen]

    def run(user, seed, goal):
        session = simulated(zsession, user, seed, "easy", "timid")
        results[user] = (session, session.run([EpisodeSpec(params, goal, "timid", 3)])[0])

    threads = [
        threading.Thread(target=run, args=("erin", 1, 0)),
        threading.Thread(target=run, args=("frank", 2, 1)),
    ]
    for t in threads:
        t.start()
    for t in threads:
        t.join(60)
    for w in watchers:
        w.undeclare()
    for user, (session, result) in results.items():
        assert result.success, user
        assert session.demos[0]["user"] == user
        assert session.demos[0]["session"] == session.client.session
        assert seen[user] == {session.client.session}
    assert results["erin"][0].scene.seed != results["frank"][0].scene.seed


def test_the_deadman_holds_the_arm_when_input_stops(zsession):
    states = []
    client = SessionClient.start(
        zsession,
        "grace",
        SessionOptions(seed=1, arbitration="none"),
        subscriptions={"state": lambda p: states.append((time.monotonic(), STATE.parse(p)))},
    )
    try:
        start = time.monotonic()
        while time.monotonic() - start < 0.6:
            client.send(move(0.08))
            time.sleep(0.01)
        stopped = time.monotonic()
        time.sleep(0.6)
        moving = [s for t, s in states if start + 0.3 < t < stopped]
        assert moving and not any(s["holding"] for s in moving)
        after = [s for t, s in states if t > stopped + 0.3]
        assert after and all(s["holding"] for s in after)
        travel = np.linalg.norm(np.subtract(after[-1]["position"], after[0]["position"]))
        assert travel < 1e-3
        assert np.linalg.norm(np.subtract(after[0]["position"], moving[0]["position"])) > 0.01
    finally:
        client.end()
        client.close()


def test_every_class_of_bad_input_is_refused_and_the_sender_told(zsession):
    client = SessionClient.start(zsession, "heidi", SessionOptions(seed=2))
    errors = Inbox(zsession, client.keys["error"])
    stranger = Inbox(zsession, "assist/v1/heidi/nosuch/error")
    beliefs = Inbox(zsession, client.keys["belief"])
    try:
        put = lambda payload: zsession.put(client.keys["input"], payload)  # noqa: E731
        cases = [
            (b"{oops", "malformed_json"),
            (dumps({"schema": "assist.input/9", "linear": [0, 0, 0]}), "wrong_schema"),
            (b'{"schema": "assist.input/1", "linear": [NaN, 0, 0]}', "not_finite"),
            (b'{"schema": "assist.input/1", "linear": [0, 1e999, 0]}', "not_finite"),
            (dumps({"schema": "assist.input/1", "linear": [5, 0, 0]}), "out_of_range"),
        ]
        for payload, code in cases:
            put(payload)
            error = errors.wait(error_of(code))
            assert error is not None, code
            assert error["service"] == "assist" and error["key"] == client.keys["input"]
        zsession.put(
            "assist/v1/heidi/nosuch/input", dumps({"schema": "assist.input/1", "linear": [0, 0, 0]})
        )
        assert stranger.wait(error_of("unknown_session")) is not None
        limits = np.array([2.9, 1.76, 2.9, -0.07, 2.9, 3.75, 2.9])
        zsession.put(
            client.keys["command"],
            dumps(
                {
                    "schema": "assist.command/1",
                    "episode": 0,
                    "tick": 0,
                    "joints": (limits + 1).tolist(),
                }
            ),
        )
        error = errors.wait(lambda p: (e := ERROR.parse(p))["service"] == "robot" and e)
        assert error["code"] == "out_of_range" and "limits" in error["message"]
        for extra, code in (
            ({"twist": [0.0] * 6, "aperture": 0.04}, "wrong_schema"),  # fingers with joints only
            ({"joints": limits.tolist(), "aperture": 0.09}, "out_of_range"),  # wider than open
        ):
            command = {"schema": "assist.command/1", "episode": 0, "tick": 0, **extra}
            zsession.put(client.keys["command"], dumps(command))
            error = errors.wait(
                lambda p, code=code: (
                    (e := ERROR.parse(p))["service"] == "robot"
                    and e["code"] == code
                    and "aperture" in e["message"]
                )
            )
            assert error, extra
        with pytest.raises(ProtocolError) as info:
            query(zsession, keys.start_key("heidi"), b"[", SESSION_STARTED)
        assert info.value.code == "malformed_json"
        with pytest.raises(ProtocolError) as info:
            query(
                zsession,
                keys.start_key("heidi"),
                SESSION_START.dump(difficulty="medium"),
                SESSION_STARTED,
            )
        assert info.value.code == "out_of_range"
        with pytest.raises(ProtocolError) as info:
            query(
                zsession,
                keys.start_key("heidi"),
                SESSION_START.dump(arbitration="bold"),
                SESSION_STARTED,
            )
        assert info.value.code == "out_of_range"
        # still serving: a good input gets a belief
        client.send(move(0.02))
        assert beliefs.wait(lambda p: BELIEF.parse(p)["status"] == "assisting") is not None
        stats = query(zsession, keys.stats_key("assist"), b"", STATS)
        assert stats["counters"]["refused.not_finite"] >= 2
    finally:
        for inbox in (errors, stranger, beliefs):
            inbox.close()
        client.end()
        client.close()


def test_input_after_the_episode_ends_is_refused(zsession):
    client = SessionClient.start(zsession, "ivan", SessionOptions(seed=2))
    errors = Inbox(zsession, client.keys["error"])
    demos = Inbox(zsession, client.keys["demo"])
    try:
        client.send(move(0.01))
        client.send(move(0.0, close=True))
        demo = demos.wait(lambda p: DEMO.parse(p))
        assert demo["outcome"] == "closed" and demo["at_goal"] is None
        client.send(move(0.01))
        assert errors.wait(error_of("episode_over")) is not None
        assert client.next_episode()["episode"] == 1
    finally:
        errors.close()
        demos.close()
        client.end()
        client.close()


def test_status_and_simulate_commands_against_running_services(services):
    import json
    import subprocess
    import sys

    flags = [arg for endpoint in services.client_endpoints() for arg in ("-e", endpoint)]
    cli = [sys.executable, "-m", "cli"]
    status = subprocess.run(
        [*cli, "status", *flags, "--json"], capture_output=True, text=True, timeout=60
    )
    assert status.returncode == 0, status.stderr
    report = json.loads(status.stdout)
    assert set(report) == {"robot", "assist", "goal-learner", "legibility"}
    assert report["assist"]["stats"]["service"] == "assist"
    users = ["--users", "2", "--episodes", "1", "--difficulty", "wall", "--policy", "optimised"]
    simulate = subprocess.run(
        [*cli, "simulate", "--use-running", *flags, *users, "--json"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert simulate.returncode == 0, simulate.stderr
    summary = json.loads(simulate.stdout)
    assert summary["episodes"] == 2 and 0.0 <= summary["success_rate"] <= 1.0


def test_the_protocol_docs_worked_example_runs(services, tmp_path):
    """docs/protocol.md's examples (a session, a guessing session), stock zenoh only,
    against the running services."""
    import re
    import subprocess
    import sys
    from pathlib import Path

    doc = (Path(__file__).resolve().parents[2] / "docs" / "protocol.md").read_text()
    session, guessing = re.findall(r"```python\n(.*?)```", doc, flags=re.S)
    robot, assist, _, legibility = services.client_endpoints()
    session = session.replace("tcp/127.0.0.1:7451", robot).replace("tcp/127.0.0.1:7452", assist)
    guessing = guessing.replace("tcp/127.0.0.1:7454", legibility)
    for name, code, expected in (
        ("session", session, "demo outcome closed"),
        ("guessing", guessing, "version 5 weights"),
    ):
        script = tmp_path / f"{name}.py"
        script.write_text(code)
        result = subprocess.run(
            [sys.executable, str(script)], capture_output=True, text=True, timeout=120
        )
        assert result.returncode == 0, result.stderr
        assert expected in result.stdout, result.stdout


def test_the_optimised_p_through_the_services_is_the_in_process_one(zsession):
    """On the simulated clock the assist service plans inline, from the scene it got in
    the robot's message: the episode is the one the in-process study runs, tick for tick."""
    from sim.policies import p_policy
    from sim.world import open_world
    from tests.helpers import episode

    params = sample_user("direct", np.random.default_rng(4))
    session = simulated(zsession, "pat", 1, "wall", "aggressive", policy="optimised")
    served = session.run([EpisodeSpec(params, 0, "aggressive", 3, keep_trace=True)])[0]
    world = open_world(1, "wall")
    try:
        local, straight = (
            episode(world, params, 0, "aggressive", 3, keep_trace=True, p_policy=p)
            for p in (p_policy("optimised", world.scene), None)
        )
    finally:
        world.close()
    assert served.success and local.success
    assert served.ticks == local.ticks != straight.ticks
    assert np.abs(served.trace.position - local.trace.position).max() < 1e-9
    assert not session.errors


def test_the_optimised_p_on_the_real_clock_plans_off_the_input_path(zsession):
    """Real clock: the plans are made in the assist service's planner process, and the user
    still gets there; the process outlives the session that started it."""

    def plans() -> int:
        return query(zsession, keys.stats_key("assist"), b"", STATS)["counters"].get("plans", 0)

    for name, seed in (("quinn", 5), ("rosa", 6)):
        before = plans()
        params = sample_user("over", np.random.default_rng(seed))
        session = simulated(zsession, name, 1, "wall", "aggressive", "real", "optimised")
        assert session.client.started["policy"] == "optimised"
        result = session.run([EpisodeSpec(params, 1, "aggressive", 8)])[0]
        assert result.success, session.demos[0]["outcome"]
        assert not session.errors
        assert plans() > before  # made in the planner process (how many: the host's speed)


@pytest.mark.parametrize("mode", ["aggressive", "hindsight"])
def test_a_session_through_the_services_is_the_in_process_episode_tick_for_tick(zsession, mode):
    """One tick, written once: the assist service and the in-process episode step the same
    Assistant and record the same Recording, so a simulated-clock session is the episode,
    blended or by hindsight."""
    from sim.episode import run_episode
    from sim.world import open_world
    from tests.helpers import assistant

    params = sample_user("around", np.random.default_rng(9))
    spec = EpisodeSpec(params, 1, mode, 21, decoy=0)
    session = simulated(zsession, f"quentin-{mode}", 4, "hard", mode)
    session.run([spec])
    served = session.demos[0]
    world = open_world(4, "hard")
    try:
        local = run_episode(world, assistant(world, mode), spec.user(world.scene, 0.01))
    finally:
        world.close()
    assert served["ticks"] == local["ticks"] > 50
    assert (served["outcome"], served["at_goal"]) == (local["outcome"], local["at_goal"])
    columns = (
        "position",
        "user_twist",
        "command_twist",
        "robot_twist",
        "posterior",
        "alpha",
        "joints",
        "aperture",
    )
    for column in columns:
        np.testing.assert_allclose(np.array(served[column]), local[column], atol=1e-9)


def test_a_trial_with_the_robot_made_wrong_is_the_in_process_episode_and_is_stored(zsession):
    """A study's trial through the services: the robot's belief biased toward the wrong goal
    as in process (tick for tick), the trial in the demo and in the store."""
    from learners.intent.scripted import script_of
    from services.store import Store
    from sim.episode import run_episode
    from sim.world import open_world
    from tests.helpers import assistant

    params = sample_user("direct", np.random.default_rng(4))
    right = EpisodeSpec(params, 1, "aggressive", 5)
    wrong = EpisodeSpec(params, 1, "aggressive", 5, robot_wrong=0)
    session = simulated(zsession, "rosa", 4, "hard", "aggressive")
    session.run([right, wrong])
    served = session.demos[1]
    assert served["trial"] == {"target": 1, "wrong": {"goal": 0, "until": 0.6, "bias": 4.0}}
    world = open_world(4, "hard")
    try:
        local_assistant = assistant(world, "aggressive")
        local_assistant.script = script_of(wrong.trial(), world.scene.goal_set())
        local = run_episode(world, local_assistant, wrong.user(world.scene, 0.01))
    finally:
        world.close()
    assert served["ticks"] == local["ticks"] > 50
    for column in ("position", "posterior", "alpha", "command_twist"):
        np.testing.assert_allclose(np.array(served[column]), local[column], atol=1e-9)
    posterior = np.array(served["posterior"])
    assert posterior[0, 0] > 0.9  # wrong from the first tick
    assert posterior[-1].argmax() == 1  # and right once released
    for _ in range(100):
        with Store(os.environ["ASSIST_DB"]) as store:
            trials = {d["episode"]: d["trial"] for d in store.demos("rosa", columns=False)}
        if len(trials) == 2:
            break
        time.sleep(0.1)
    assert trials == {0: None, 1: served["trial"]}
