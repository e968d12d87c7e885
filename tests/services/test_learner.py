"""The goal-learner service: demos in, model versions out, bad demos refused."""

from __future__ import annotations

import time

import numpy as np
import pytest

from learners.features import DEFAULT_WEIGHTS, N_FEATURES, StraightLineCost
from learners.routes import RouteCost
from protocols.messages import ERROR
from protocols.schema import ProtocolError, dumps
from services.assist import user_predictor
from services.client import SessionClient, query_model
from services.learner import add_demo, demo_weight, learned_weights, new_learner
from services.simulate import EpisodeSpec, SimulatedSession
from sim.scenes import make_scene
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
    session = SimulatedSession(zsession, "lena", 2, "easy", "none", clock="sim")
    outcomes = session.run([EpisodeSpec(params, 0, "none", 1), EpisodeSpec(params, 1, "none", 2)])
    learned = sum(o.success for o in outcomes)
    assert learned >= 1
    model = wait_for_model(zsession, "lena", learned)
    weights = np.array(model["params"]["weights"])
    assert weights.shape == (N_FEATURES,) and np.all(weights >= 0) and model["current"]
    assert model["metrics"]["demos"] == learned
    client = SessionClient.start(zsession, "lena", seed=2, clock="real")
    try:
        assert client.started["model_version"] == model["version"]
    finally:
        client.end()
        client.close()


def test_a_user_with_nothing_stored_is_unknown(zsession):
    with pytest.raises(ProtocolError) as info:
        query_model(zsession, "nobody-at-all")
    assert info.value.code == "unknown_user"
    client = SessionClient.start(zsession, "newcomer", seed=1, clock="real")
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


def test_the_rejection_rule():
    goal = 0
    right = np.tile([0.9, 0.1], (100, 1))
    wrong = np.tile([0.1, 0.9], (100, 1))
    demo = {"outcome": "closed", "at_goal": goal, "posterior": right, "alpha": np.full(100, 0.8)}
    assert demo_weight(demo) == (1.0, "")
    bent = {**demo, "posterior": np.vstack([wrong[:40], right[:60]])}
    weight, reason = demo_weight(bent)
    assert weight == 0.0 and "40%" in reason
    half = {**demo, "posterior": np.vstack([wrong[:15], right[:85]])}
    assert demo_weight(half)[0] == 0.5
    timid = {**bent, "alpha": np.zeros(100)}  # wrong, but the robot did not lead: kept
    assert demo_weight(timid)[0] == 1.0
    assert demo_weight({**demo, "outcome": "ended", "at_goal": None})[0] == 0.0


def test_sessions_refuse_the_reserved_name(zsession):
    with pytest.raises(ProtocolError) as info:
        SessionClient.start(zsession, "olga", name="model")
    assert info.value.code == "bad_key"


def test_a_learned_user_is_predicted_along_routes_past_the_wall():
    scene = make_scene(4, "wall")
    default = user_predictor(scene, DEFAULT_WEIGHTS, None)
    learned = user_predictor(scene, np.array([1.0, 0, 0, 2.0, 0, 0.05, 0]), 3)
    assert isinstance(default.cost, StraightLineCost)
    assert isinstance(learned.cost, RouteCost) and learned.cost.obstacles == scene.obstacles


def test_the_learner_starts_at_the_default_weights_and_stores_them_path_scaled():
    learner = new_learner()
    np.testing.assert_allclose(learned_weights(learner), DEFAULT_WEIGHTS)
    scene = make_scene(4, "wall")
    goal = 0
    grasp = scene.objects[goal].grasps[0]
    start = scene.start_position
    over = np.array([start[0], start[1], 0.45])
    path = np.vstack(
        [np.linspace(start, over, 20), np.linspace(over, grasp.pregrasp, 40), grasp.position]
    )
    orientations = np.tile(grasp.orientation, (len(path), 1))
    add_demo(learner, scene, path, orientations, goal, 1.0)
    learner.fit()
    weights = learned_weights(learner)
    kept = learner.demo_features[:1]
    assert float((kept @ weights)[0]) == pytest.approx(float(kept[0, 0]), rel=1e-6)
