"""The goal-learner service: demos in, model versions out, bad demos refused."""

from __future__ import annotations

import time

import numpy as np
import pytest

from clients.session import SessionClient, query_model
from clients.simulated import SimulatedSession
from learners.features import N_FEATURES
from protocols.messages import ERROR, SessionOptions
from protocols.schema import ProtocolError, dumps
from sim.episode import EpisodeSpec
from sim.users import sample_user
from tests.services.conftest import Inbox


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


def _bad_demo(**change) -> dict:
    ticks = 5
    demo = {
        "schema": "assist.demo/1",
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
        ({"user": "someone-else"}, "wrong_schema"),
        ({"goals": ["a", "b"]}, "wrong_schema"),
    ],
)
def test_bad_demos_are_refused_and_change_no_model(zsession, change, code):
    errors = Inbox(zsession, "assist/v1/mike/s1/error")
    try:
        zsession.put("assist/v1/mike/s1/demo", dumps(_bad_demo(**change)))
        error = errors.wait(lambda p: (e := ERROR.parse(p))["service"] == "goal-learner" and e)
        assert error is not None and error["code"] == code, error
    finally:
        errors.close()
    with pytest.raises(ProtocolError):
        query_model(zsession, "mike")


def test_a_nan_in_a_demo_is_refused(zsession):
    errors = Inbox(zsession, "assist/v1/mike/s1/error")
    try:
        payload = dumps(_bad_demo()).replace(b'"alpha":[0,0,0,0,0]', b'"alpha":[NaN,0,0,0,0]')
        zsession.put("assist/v1/mike/s1/demo", payload)
        error = errors.wait(lambda p: (e := ERROR.parse(p))["service"] == "goal-learner" and e)
        assert error is not None and error["code"] == "not_finite"
    finally:
        errors.close()


def test_sessions_refuse_the_reserved_name(zsession):
    with pytest.raises(ProtocolError) as info:
        SessionClient.start(zsession, "olga", SessionOptions(session="model"))
    assert info.value.code == "bad_key"
