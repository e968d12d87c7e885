"""The feedback each episode gets, through the services: published, stored, answered."""

from __future__ import annotations

import time

import numpy as np
import pytest

from clients.simulated import SimulatedSession
from protocols import keys
from protocols.messages import FEEDBACK, FEEDBACK_HISTORY, TIP_KINDS, SessionOptions
from protocols.schema import ProtocolError
from services.bus import query
from sim.episode import EpisodeSpec
from sim.users import sample_user
from tests.services.conftest import Inbox


def test_each_episode_gets_its_feedback_published_and_stored(zsession):
    inbox = Inbox(zsession, keys.every_session("feedback", users="fay"))
    try:
        session = SimulatedSession(zsession, "fay", SessionOptions(seed=3, clock="sim"))
        params = sample_user("direct", np.random.default_rng(1))
        # straight for goal 0; then for goal 2 by way of goal 1 (a decoy first)
        specs = [EpisodeSpec(params, 0, "timid", 21), EpisodeSpec(params, 2, "timid", 22, decoy=1)]
        results = session.run(specs)
        assert all(r.success for r in results)

        def report_of(episode: int):
            def read(payload: bytes):
                body = FEEDBACK.parse(payload)
                return body if body["episode"] == episode else None

            return read

        first, second = (inbox.wait(report_of(e)) for e in (0, 1))
    finally:
        inbox.close()
    assert first is not None and second is not None
    for report, demo in ((first, session.demos[0]), (second, session.demos[1])):
        assert report["user"] == "fay" and report["demo_id"] == demo["demo_id"]
        assert report["goal"] == demo["at_goal"]
        assert report["tip_kind"] in TIP_KINDS and report["tip"]
        assert len(report["strip"]["times"]) == len(report["strip"]["p_true"]) == 50
    # no model learned before the first demo: the belief the robot had is the reference's,
    # replayed on the user's input (the second episode had the model learned from the first)
    assert session.demos[0]["model_version"] is None
    assert first["live"] == pytest.approx(first["reference"])
    assert first["episodes_scored"] == 1 and first["best_settled_at"] is None
    assert second["episodes_scored"] == 2
    assert second["best_settled_at"] == pytest.approx(first["reference"]["settled_at"])
    # the detour by the decoy misleads the robot, toward the decoy
    assert second["live"]["settled_at"] > first["live"]["settled_at"]
    assert second["attribution"] is not None and second["attribution"]["wrong_goal"] == 1
    assert second["tip_kind"] != "clear"
    # judged against the reach the robot expects for the goal, which is read before the detour
    assert set(second["expected"]) == set(second["live"])
    assert second["expected"]["settled_at"] < second["live"]["settled_at"]

    history = query(zsession, keys.feedback_key("fay", "history"), b"", FEEDBACK_HISTORY)
    assert [r["demo_id"] for r in history["reports"]] == [first["demo_id"], second["demo_id"]]
    assert history["reports"][1] == second


def test_feedback_keys_refuse_what_is_not_theirs(zsession):
    with pytest.raises(ProtocolError) as unknown:
        query(zsession, keys.feedback_key("nobody-here", "history"), b"", FEEDBACK_HISTORY)
    assert unknown.value.code == "unknown_user"
    with pytest.raises(ProtocolError) as other:  # a query the learner has no answer for
        query(zsession, f"{keys.PREFIX}/fay/feedback/everything", b"", FEEDBACK_HISTORY)
    assert other.value.code == "bad_key"
    with pytest.raises(ProtocolError) as reserved:  # the history's key is no session's
        SimulatedSession(zsession, "fay", SessionOptions(session="feedback", clock="sim"))
    assert reserved.value.code == "bad_key"


def test_adaptive_arbitration_chooses_from_the_scene_and_the_users_record(zsession):
    from learners.assist.adaptive import (
        TrackRecord,
        adaptive_arbitration,
        record_of,
        task_difficulty,
    )
    from learners.base.scene import Scene
    from protocols.messages import RECORD

    fresh = query(zsession, keys.feedback_key("ada", "record"), b"", RECORD)
    assert fresh["episodes"] == 0 and fresh["trust"] == pytest.approx(TrackRecord().trust)
    options = SessionOptions(seed=4, clock="sim", arbitration="adaptive")
    session = SimulatedSession(zsession, "ada", options)
    started = session.runner.client.started
    difficulty = task_difficulty(Scene.from_dict(started["scene"])).value
    assert started["arbitration"] == adaptive_arbitration(difficulty, TrackRecord()).name
    params = sample_user("direct", np.random.default_rng(2))
    session.run([EpisodeSpec(params, 0, "adaptive", 31), EpisodeSpec(params, 1, "adaptive", 32)])
    first, second = session.demos[0], session.demos[1]
    assert first["arbitration"] == started["arbitration"]  # each demo says what was chosen
    history = query(zsession, keys.feedback_key("ada", "history"), b"", FEEDBACK_HISTORY)
    after_one = record_of([history["reports"][0]["live"]])
    assert second["arbitration"] == adaptive_arbitration(difficulty, after_one).name
    deadline = time.monotonic() + 10.0  # the last demo is delivered after the session ends
    while (record := query(zsession, keys.feedback_key("ada", "record"), b"", RECORD))[
        "episodes"
    ] < 2 and time.monotonic() < deadline:
        time.sleep(0.1)
    assert record["episodes"] == 2
    with pytest.raises(ProtocolError) as bad:
        SimulatedSession(zsession, "ada", SessionOptions(clock="sim", arbitration="adaptive:1"))
    assert bad.value.code == "out_of_range"
