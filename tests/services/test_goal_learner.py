"""The goal-learner service: demos in (acknowledged once stored, each id once), model
versions out, bad demos refused, one learner per store, and a dead worker's learner gone."""

from __future__ import annotations

import os
import socket
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from clients.session import SessionClient, query_model
from clients.simulated import SimulatedSession
from learners.intent.features import N_FEATURES
from protocols import keys
from protocols.messages import DEMO, DEMO_ACK, SessionOptions
from protocols.schema import ProtocolError, dumps
from services import goal_learner
from services.bus import alive_services, query
from services.ports import loopback_endpoint
from services.store import Store
from sim.episode import EpisodeSpec
from sim.users import sample_user
from tests.services.conftest import served_in_a_thread

ROOT = Path(__file__).resolve().parents[2]


def wait_for_model(zsession, user: str, version: int, timeout: float = 30.0) -> dict:
    deadline = time.monotonic() + timeout
    while True:
        try:
            model = query_model(zsession, user)
            if model["version"] >= version:
                return model
        except ProtocolError as error:
            if error.code != "unknown_user":
                raise
        if time.monotonic() > deadline:
            raise AssertionError(f"no model v{version} for {user}")
        time.sleep(0.2)


def test_demos_become_model_versions_and_the_next_session_starts_from_them(zsession):
    params = sample_user("axis", np.random.default_rng(5))
    options = SessionOptions(seed=2, arbitration="none", clock="sim")
    session = SimulatedSession(zsession, "lena", options)
    results = session.run([EpisodeSpec(params, 0, "none", 1), EpisodeSpec(params, 1, "none", 2)])
    learned = sum(r.success for r in results)
    assert learned >= 1
    model = wait_for_model(zsession, "lena", learned)
    weights = np.array(model["params"]["weights"])
    assert weights.shape == (N_FEATURES,) and np.all(weights >= 0) and model["current"]
    assert model["metrics"]["demos"] == learned
    # which predictor it serves, and the evidence for it: each demo scored before learning
    selection = model["metrics"]["selection"]
    assert model["params"]["served"] == selection["served"] == "default_straight"  # 2 demos
    assert all(len(selection["scores"][c]) == learned for c in selection["scores"])
    client = SessionClient.start(zsession, "lena", SessionOptions(seed=2))
    try:
        assert client.started["model_version"] == model["version"]
    finally:
        client.end()
        client.close()


def test_a_user_with_nothing_stored_is_unknown(zsession):
    with pytest.raises(ProtocolError) as info:
        query_model(zsession, "nobody-at-all")
    assert info.value.code == "unknown_user"
    client = SessionClient.start(zsession, "newcomer", SessionOptions(seed=1))
    try:
        assert client.started["model_version"] is None
    finally:
        client.end()
        client.close()


def _demo(**change) -> dict:
    """A demo the learner takes (it reached its one goal, the user leading), as changed."""
    ticks = 5
    demo = {
        "schema": "assist.demo/1",
        "demo_id": "mike-s1-0",
        "user": "mike",
        "session": "s1",
        "episode": 0,
        "outcome": "closed",
        "at_goal": 0,
        "ticks": ticks,
        "dt": 0.01,
        "arbitration": "none",
        "clock": "sim",
        "goals": ["a"],
        "scene": {
            "seed": 0,
            "difficulty": "easy",
            "objects": [
                {
                    "box": {
                        "name": "a",
                        "center": [0.5, 0, 0.05],
                        "half_extents": [0.02, 0.02, 0.05],
                        "yaw": 0.0,
                        "color": [1, 0, 0, 1],
                    },
                    "grasps": [
                        {
                            "position": [0.5, 0, 0.08],
                            "orientation": [1, 0, 0, 0],
                            "approach": [0, 0, -1],
                        }
                    ],
                }
            ],
            "obstacles": [],
            "start_position": [0.3, 0, 0.4],
            "start_orientation": [1, 0, 0, 0],
        },
        "model_version": None,
        "time": [0.01 * i for i in range(ticks)],
        "position": [[0.3 + 0.04 * i, 0, 0.4 - 0.06 * i] for i in range(ticks)],
        "orientation": [[1, 0, 0, 0]] * ticks,
        "user_twist": [[0] * 6] * ticks,
        "command_twist": [[0] * 6] * ticks,
        "posterior": [[1.0]] * ticks,
        "alpha": [0] * ticks,
    }
    demo.update(change)
    return demo


def deliver(zsession, demo: dict, payload: bytes | None = None) -> dict:
    """A demo delivered as the assist service delivers it (on its user's and session's
    key; `payload`: other bytes instead): its ack, or the refusal raised."""
    key = keys.learner_demo_key(demo["user"], demo["session"])
    return query(zsession, key, payload or dumps(demo), DEMO_ACK, timeout=10.0)


@pytest.mark.parametrize(
    "change, code",
    [
        ({"at_goal": 3}, "out_of_range"),
        (
            {
                "ticks": 1,
                "time": [0.0],
                "position": [[0.3, 0, 0.4]],
                "orientation": [[1, 0, 0, 0]],
                "user_twist": [[0] * 6],
                "command_twist": [[0] * 6],
                "posterior": [[1.0]],
                "alpha": [0],
            },
            "out_of_range",
        ),
        ({"goals": ["a", "b"]}, "wrong_schema"),
        ({"demo_id": None}, "wrong_schema"),
        # the arm's columns: a joint too many, a row too few, an opening that is no number
        ({"joints": [[0.0] * 8] * 5, "aperture": [0.04] * 5}, "wrong_schema"),
        ({"joints": [[0.0] * 7] * 4, "aperture": [0.04] * 5}, "out_of_range"),
        ({"joints": [[0.0] * 7] * 5, "aperture": ["wide"] * 5}, "wrong_schema"),
    ],
)
def test_bad_demos_are_refused_and_change_no_model(zsession, change, code):
    with pytest.raises(ProtocolError) as info:
        deliver(zsession, _demo(**change))
    assert info.value.code == code, info.value
    with pytest.raises(ProtocolError):
        query_model(zsession, "mike")


BACKWARDS = [0.0, 0.01, 0.02, 0.015, 0.03]


@pytest.mark.parametrize(
    "change, says",
    [  # the hostile demos issue 29 found acknowledged and learned from, and its IndexErrors
        ({"alpha": [0, 0, 5, 0, 0]}, "alpha is outside [0, 1]"),
        ({"posterior": [[2.0]] * 5}, "not a distribution"),
        ({"time": BACKWARDS}, "time runs backwards"),
        ({"position": [[10.0, 0, 0.4]] * 5}, "from the base"),
        ({"dt": 2.0**64}, "outside the control period"),
        ({"model_version": -1}, "versions start at 1"),
        ({"model_version": 10**6}, "not one of this user's models"),
        ({"arbitration": "ramp:9:9:9"}, "arbitration:"),
        ({"demo_id": "x" * 1_000_000}, "more than 256"),
        ({"demo_id": "mike\nforged line"}, "control character"),
        ({"goals": ["a\u0000"]}, "control character"),
        ({"position": []}, "position has 0 rows"),
        ({"orientation": []}, "orientation has 0 rows"),
        ({"orientation": [[2, 0, 0, 0]] * 5}, "unit quaternion"),
        ({"tick_dt": [0.01, 0.01, 5.0, 0.01, 0.01]}, "tick_dt"),
        ({"ticks": 10**7}, "more than 100000"),
        ({"episode": 2**62}, "more than 1000000"),
    ],
)
def test_demos_that_make_no_physical_sense_are_refused_before_anything_is_kept(
    zsession, change, says
):
    demo = _demo(**{"user": "hostile", "demo_id": f"hostile-{len(says)}", **change})
    with pytest.raises(ProtocolError) as info:
        deliver(zsession, demo)
    assert info.value.code == "out_of_range" and says in info.value.message, info.value
    with pytest.raises(ProtocolError):
        query_model(zsession, "hostile")  # nothing was learned


def test_session_records_that_make_no_sense_are_not_kept(zsession):
    from protocols.messages import SESSION_RECORD, timestamp

    good = {
        "user": "rex",
        "session": "s1",
        "seed": 0,
        "difficulty": "easy",
        "arbitration": "timid",
        "policy": "straight",
        "clock": "sim",
        "scene": _demo()["scene"],
        "started_at": "2026-12-24T10:00:00+00:00",
        "ended_at": None,
        "outcome": "running",
        "episodes": 0,
    }
    hostile = [
        {"arbitration": "x" * 1_000_000},
        {"started_at": "not a date"},
        {"started_at": "2026-12-24T10:00:00"},  # no zone
        {"ended_at": "2026-12-24T09:00:00+00:00", "outcome": "ended"},  # before the start
        {"episodes": 2**63 - 1},
        {"arbitration": "timid\u0000"},
        {"arbitration": "bold"},
    ]
    key = keys.session_key("rex", "s1", "record")
    for change in hostile:
        zsession.put(key, SESSION_RECORD.dump(**{**good, **change}))
    zsession.put(key, SESSION_RECORD.dump(**{**good, "started_at": timestamp()}))
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline:
        with Store(os.environ["ASSIST_DB"]) as store:
            if "rex" in store.users() and store.sessions("rex"):
                break
        time.sleep(0.1)
    with Store(os.environ["ASSIST_DB"]) as store:
        (kept,) = store.sessions("rex")
    assert kept["arbitration"] == "timid" and kept["episodes"] == 0  # only the sane one


def test_a_demo_delivered_for_another_user_is_refused(zsession):
    with pytest.raises(ProtocolError) as info:
        deliver(zsession, _demo(), dumps(_demo(user="someone-else")))
    assert info.value.code == "wrong_schema"


def test_a_nan_in_a_demo_is_refused(zsession):
    payload = dumps(_demo()).replace(b'"alpha":[0,0,0,0,0]', b'"alpha":[NaN,0,0,0,0]')
    with pytest.raises(ProtocolError) as info:
        deliver(zsession, _demo(), payload)
    assert info.value.code == "not_finite"


def test_a_demo_is_acked_once_stored_and_a_resent_one_is_a_duplicate(zsession):
    demo = _demo(user="nora", demo_id="nora-s1-0-a81f")
    ack = deliver(zsession, demo)
    assert ack["demo_id"] == "nora-s1-0-a81f" and not ack["duplicate"] and ack["version"] == 1
    with Store(os.environ["ASSIST_DB"]) as store:  # the services' store, read once acked
        assert store.has_demo("nora-s1-0-a81f")
        assert [m["version"] for m in store.history("nora")] == [1]
    again = deliver(zsession, demo)
    assert again == {**ack, "duplicate": True, "version": None}
    with Store(os.environ["ASSIST_DB"]) as store:
        assert len(store.demos("nora")) == 1
        assert [m["version"] for m in store.history("nora")] == [1]
    assert query_model(zsession, "nora")["metrics"]["demos"] == 1


def test_a_second_learner_on_the_same_store_refuses_to_start_and_says_why(services):
    """The services' learner holds $ASSIST_DB; another one there exits 1 naming it."""
    with loopback_endpoint() as endpoint:
        result = subprocess.run(
            [sys.executable, "-m", "cli", "serve", "goal-learner", "-l", endpoint],
            capture_output=True,
            text=True,
            cwd=ROOT,
            timeout=60,
        )
    holder = services.procs["goal-learner"].pid
    assert result.returncode == 1
    assert (
        result.stderr.strip()
        .splitlines()[-1]
        .endswith(
            f"refused to start: {os.environ['ASSIST_DB']} is already written by pid {holder} "
            f"on host {socket.gethostname()}"
        )
    )


def test_a_learner_whose_worker_dies_withdraws_its_token_and_exits_1(tmp_path, monkeypatch):
    def broken(*args, **kwargs):
        raise sqlite3.OperationalError("disk I/O error")

    monkeypatch.setattr(Store, "add_demo", broken)
    db = str(tmp_path / "l.db")
    with served_in_a_thread(goal_learner.serve, "goal-learner", db) as (zs, server, exits):
        with pytest.raises(ProtocolError) as info:
            deliver(zs, _demo(user="olaf"))
        assert info.value.code == "unavailable"  # no reply at all: to be sent again
        server.join(timeout=10)
        assert exits == [1]
        assert "goal-learner" not in alive_services(zs, timeout=0.5)
    with Store(tmp_path / "l.db") as store:
        assert store.users() == []


def test_sessions_refuse_the_reserved_name(zsession):
    with pytest.raises(ProtocolError) as info:
        SessionClient.start(zsession, "olga", SessionOptions(session="model"))
    assert info.value.code == "bad_key"


def test_an_empty_session_name_is_refused_and_a_named_one_is_128_random_bits(zsession):
    with pytest.raises(ProtocolError) as info:  # straight on the wire: no client to fill it in
        query(
            zsession,
            keys.start_key("olga"),
            b'{"schema": "assist.session.start/1", "session": "", "clock": "sim"}',
            DEMO_ACK,
        )
    assert info.value.code == "bad_key"
    client = SessionClient(zsession, "olga")
    assert len(client.session) == 32 and int(client.session, 16) >= 0


def test_a_restarted_learner_serves_what_the_evidence_had_chosen(tmp_path):
    from types import SimpleNamespace

    from learners.costs.selection import Selection

    chosen = Selection()
    for value in (-0.1, -0.15, -0.05):  # mean log P(goal) per demo
        chosen.add({"learned": value, "default_routes": -0.7, "default_straight": -0.7})
    assert chosen.served == "learned"
    with Store(tmp_path / "assist.db") as store:
        store.save_model("rita", goal_learner.KIND, {"weights": [1.0] * N_FEATURES}, {})
        store.save_model(
            "rita",
            goal_learner.KIND,
            {"weights": [1.0] * N_FEATURES},
            {"selection": chosen.as_dict()},
        )
        service = SimpleNamespace(learners={})  # the state a restart rebuilds
        goal_learner.GoalLearnerService._learning(service, store, "rita")
        assert service.learners["rita"].selection.served == "learned"
        assert service.learners["rita"].selection.scores == chosen.scores
        goal_learner.GoalLearnerService._learning(service, store, "newcomer")
        assert service.learners["newcomer"].selection.served == "default_straight"


@pytest.mark.slow
def test_the_learning_bench_serves_what_the_goal_learner_serves_on_the_same_demos(zsession):
    """One learning step everywhere: the demos a bench user gives, delivered over the wire,
    make the goal-learner store the weights and served predictors the bench computed."""
    from bench.learning import LearningConfig, UserJob, _learn, record_episode, wire_demo
    from sim.users import sample_true_weights

    job = UserJob("around", 0, False, LearningConfig(demos=5, seed=3))
    rng = np.random.default_rng(3)
    params, weights = sample_user("around", rng), sample_true_weights("around", rng)
    demos = [record_episode(job, 2, k, params, weights) for k in range(job.config.demos)]
    timings = {k: [] for k in ("update_ms", "demo_write_ms", "model_write_ms", "kept")}
    curve, served = _learn(job, demos, None, True, timings)
    user = "bench-twin"
    for k, (scene, demo) in enumerate(demos):
        wire = wire_demo(demo, scene, user, k)
        deliver(zsession, wire, DEMO.dump(**wire))
    with Store(os.environ["ASSIST_DB"]) as store:
        versions = store.history(user)
    learned = [k + 1 for k, weight in enumerate(timings["kept"]) if weight > 0]
    assert len(versions) == len(learned) >= 3
    assert [v["params"]["served"] for v in versions] == [served[k] for k in learned]
    for version, k in zip(versions, learned, strict=True):
        np.testing.assert_allclose(version["params"]["weights"], curve[k], atol=1e-9)
