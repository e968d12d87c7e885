"""The legibility service end to end over Zenoh: a simulated observer's guessing session
stored as observer model versions, the next session resuming from them, and every bad
answer refused with its code and nothing stored."""

from __future__ import annotations

import logging
import math
import sqlite3
import subprocess
import sys
import threading
import time

import numpy as np
import pytest
import zenoh

from clients.guesser import GuessingClient, run_simulated_guesser
from learners.legibility.committee import POSTERIOR_SAMPLE
from learners.legibility.cue_bank import BANK
from protocols import keys
from protocols.messages import (
    GUESS,
    GUESS_REPLY,
    GUESSING_START,
    GUESSING_STARTED,
    MODEL,
    MODEL_HISTORY,
)
from protocols.schema import ProtocolError
from services import legibility, store_worker
from services.bus import alive_services, query, zenoh_config
from services.store import Store
from sim.observers import draw_observers
from tests.services.conftest import served_in_a_thread


def _history(zsession, user: str) -> list[dict]:
    return query(zsession, keys.observer_model_key(user, "history"), b"", MODEL_HISTORY)["models"]


def test_a_guessing_session_is_stored_and_the_next_one_resumes_from_it(zsession):
    observer = draw_observers(1, seed=3)[0]
    rng = np.random.default_rng(0)
    first = run_simulated_guesser(GuessingClient(zsession, "gwen", "g1"), observer, 0, 6, rng)
    assert first["started"]["model_version"] is None  # a new user starts from the prior
    snippet = first["started"]["snippet"]
    assert len(snippet["joints"][0]) == 7 and snippet["times"][-1] == snippet["stop_s"]
    assert first["last"]["done"] and first["last"]["answered"] == 6
    assert len(first["roundtrip_ms"]) == 6
    current = query(zsession, keys.observer_model_key("gwen", "current"), b"", MODEL)
    assert current["kind"] == "observer" and current["version"] == 6 and current["current"]
    assert math.isclose(sum(current["params"]["weights"]), 1.0)
    assert current["params"]["cues"] == list(BANK) and len(current["params"]["weights"]) == 8
    assert set(current["params"]["members"]) == {"cues", "bank"}
    assert math.isclose(sum(current["params"]["members"].values()), 1.0)
    assert current["params"]["prior_version"] is None  # no population prior was fitted
    second = GuessingClient(zsession, "gwen", "g2").start(seed=0, queries=2, play=False)
    assert second["model_version"] == 6
    reply = GuessingClient(zsession, "gwen", "g2").guess(second["snippet"]["query"], goal=0)
    assert reply["model_version"] == 7 and not reply["done"]
    parents = {m["version"]: m["params"]["parent"] for m in _history(zsession, "gwen")}
    assert parents[7] == 6 and parents[1] is None


def test_bad_answers_are_refused_with_their_codes_and_nothing_is_stored(zsession):
    client = GuessingClient(zsession, "gabe", "g1")
    started = client.start(seed=0, queries=5, play=False)
    shown = started["snippet"]["query"]
    goals = len(started["scene"]["objects"])
    key = keys.session_key("gabe", "g1", "guess")
    cases = [
        ({"query": shown + 1, "goal": 0}, "unknown_query"),  # not the one shown
        ({"query": shown, "goal": goals}, "out_of_range"),
        ({"query": shown, "goal": 0, "not_sure": True}, "wrong_schema"),
        ({"query": shown}, "wrong_schema"),
    ]
    for body, code in cases:
        with pytest.raises(ProtocolError) as info:
            query(zsession, key, GUESS.dump(**body), GUESS_REPLY)
        assert info.value.code == code, body
    with pytest.raises(ProtocolError) as info:  # NaN on the wire
        query(zsession, key, b'{"schema": "assist.guess/1", "query": 0, "confidence": NaN}', GUESS)
    assert info.value.code in ("not_finite", "malformed_json")
    with pytest.raises(ProtocolError) as info:  # the same session name under another user
        query(
            zsession,
            keys.session_key("gina", "g1", "guess"),
            GUESS.dump(query=shown, goal=0),
            GUESS_REPLY,
        )
    assert info.value.code == "unknown_session"
    with pytest.raises(ProtocolError) as info:
        query(zsession, keys.observer_model_key("gabe", "current"), b"", MODEL)
    assert info.value.code == "unknown_user"  # nothing was stored for gabe
    reply = client.guess(shown, not_sure=True)
    assert reply["model_version"] == 1
    with pytest.raises(ProtocolError) as info:
        client.guess(shown, goal=0)
    assert info.value.code == "unknown_query" and "answered already" in info.value.message
    assert len(_history(zsession, "gabe")) == 1


def test_bad_starts_are_refused_with_their_codes(zsession):
    key = keys.session_key("gus", "g1", "guessing")
    for body, code in (
        (b'{"schema": "assist.guessing.start/1", "queries": 0}', "out_of_range"),
        (b'{"schema": "assist.guessing.start/1", "mode": "psychic"}', "out_of_range"),
        (b'{"schema": "assist.guessing.start/1", "seed": -1}', "out_of_range"),
        (b'{"schema": "assist.guessing.start/1", "sure": NaN}', "not_finite"),
        (b'{"schema": "assist.guess/1", "query": 0}', "wrong_schema"),
        (b"[1, 2", "malformed_json"),
    ):
        with pytest.raises(ProtocolError) as info:
            query(zsession, key, body, GUESSING_STARTED)
        assert info.value.code in (code, "malformed_json"), body
    GuessingClient(zsession, "gus", "g1").start(seed=0, queries=2, play=False)
    with pytest.raises(ProtocolError, match="is running"):
        query(zsession, key, GUESSING_START.dump(seed=0), GUESSING_STARTED)


def test_values_at_and_past_their_bounds(zsession):
    at = GuessingClient(zsession, "gill", "edge").start(seed=0, queries=200, sure=1.0, play=False)
    assert at["queries"] == 200  # at the bound: taken
    with pytest.raises(ProtocolError) as info:
        query(
            zsession,
            keys.session_key("gill", "past", "guessing"),
            b'{"schema": "assist.guessing.start/1", "queries": 201}',
            GUESSING_STARTED,
        )
    assert info.value.code == "out_of_range"
    client = GuessingClient(zsession, "gill", "edge")
    shown = at["snippet"]["query"]
    with pytest.raises(ProtocolError) as info:
        client.guess(shown, goal=0, confidence=1.5)
    assert info.value.code == "out_of_range"
    reply = client.guess(shown, goal=len(at["scene"]["objects"]) - 1, confidence=0.0)
    assert reply["done"]  # sure=1.0: any belief is sure enough, so one guess ends it


def test_press_when_sure_answers_with_the_time_and_is_stored_so(zsession):
    """A press-when-sure session shows whole motions; each answer says when the user
    stopped it, and is stored as not sure at the checkpoints before and the guess there."""
    import os

    observer = draw_observers(1, seed=4)[0]
    client = GuessingClient(zsession, "pia", "p1")
    run = run_simulated_guesser(client, observer, 0, 4, np.random.default_rng(2), press=True)
    snippet = run["started"]["snippet"]
    assert snippet["press"] and snippet["stop_s"] == snippet["times"][-1]
    assert snippet["stop_s"] > 2.0  # the whole motion, not a stop of it
    assert run["last"]["done"] and run["last"]["answered"] == 4
    with Store(os.environ["ASSIST_DB"]) as store:
        guesses = store.guesses("pia")
    assert len(guesses) == 4 and all(g["pressed_at"] is not None for g in guesses)
    assert all(np.asarray(g["features"]).ndim == 3 for g in guesses)
    assert all(g["query"]["stop"] == 0.5 for g in guesses)  # one query per motion
    second = GuessingClient(zsession, "pia", "p2").start(seed=0, queries=3, press=True, play=False)
    assert second["model_version"] == 4  # resumed from the press answers
    bad = GuessingClient(zsession, "pia", "p2")
    shown, end = second["snippet"]["query"], second["snippet"]["stop_s"]
    for kwargs, code in (
        ({"goal": 0}, "wrong_schema"),  # no pressed_at
        ({"goal": 0, "pressed_at": end + 0.1}, "out_of_range"),  # past the motion
        ({"goal": 0, "pressed_at": -0.1}, "out_of_range"),
    ):
        with pytest.raises(ProtocolError) as info:
            bad.guess(shown, **kwargs)
        assert info.value.code == code, kwargs
    with pytest.raises(ProtocolError) as info:
        query(
            zsession,
            keys.session_key("pia", "p2", "guess"),
            b'{"schema": "assist.guess/1", "query": %d, "goal": 0, "pressed_at": NaN}' % shown,
            GUESS_REPLY,
        )
    assert info.value.code in ("not_finite", "malformed_json")
    assert bad.guess(shown, goal=1, pressed_at=end)["model_version"] == 5  # at the end: taken
    stops = GuessingClient(zsession, "pia", "s1")
    started = stops.start(seed=0, queries=2, play=False)
    assert not started["snippet"]["press"]
    with pytest.raises(ProtocolError) as info:  # a time for a snippet that stops by itself
        stops.guess(started["snippet"]["query"], goal=0, pressed_at=0.5)
    assert info.value.code == "wrong_schema"
    assert len(_history(zsession, "pia")) == 5


def test_a_legible_session_gets_the_p_made_for_the_users_observer_model(zsession):
    """`policy: "legible"` through the services: the P made for the user's stored observer
    model, on the simulated clock the in-process episode tick for tick; a user with no
    observer model gets the optimised P, and is told so."""
    from clients.simulated import SimulatedSession
    from learners.assist.legible_p import LegibleP
    from learners.legibility.observer import Theta
    from protocols.messages import SessionOptions
    from sim.episode import EpisodeSpec
    from sim.users import sample_user
    from sim.world import open_world
    from tests.helpers import episode

    observer = draw_observers(1, seed=5)[0]
    run_simulated_guesser(
        GuessingClient(zsession, "lea", "g1"), observer, 0, 3, np.random.default_rng(1)
    )
    model = query(zsession, keys.observer_model_key("lea", "current"), b"", MODEL)
    legible = SessionOptions(
        seed=1, difficulty="legibility", arbitration="aggressive", clock="sim", policy="legible"
    )
    session = SimulatedSession(zsession, "lea", legible)
    assert session.client.started["policy"] == "legible"
    assert session.client.started["observer_version"] == model["version"] == 3
    params = sample_user("direct", np.random.default_rng(4))
    spec = EpisodeSpec(params, 1, "aggressive", 3, keep_trace=True)
    served = session.run([spec])[0]
    rows = np.asarray(model["params"]["sample"])  # the posterior sample legible motion is for
    assert rows.shape == (POSTERIOR_SAMPLE, 8 + 2)
    theta = Theta.of_rows(rows)
    world = open_world(1, "legibility")
    try:
        local = episode(
            world,
            params,
            1,
            "aggressive",
            3,
            keep_trace=True,
            p_policy=LegibleP(world.scene, theta),
        )
        straight = episode(world, params, 1, "aggressive", 3, keep_trace=True)
    finally:
        world.close()
    assert served.success and local.success
    assert served.ticks == local.ticks != straight.ticks
    assert np.abs(served.trace.position - local.trace.position).max() < 1e-9
    assert not session.errors
    nobody = SimulatedSession(zsession, "noel", legible)
    assert nobody.client.started["policy"] == "optimised"
    assert nobody.client.started["observer_version"] is None
    nobody.client.close()


def test_the_robot_plays_each_snippet_for_a_viewer_and_closes_the_world_after(zsession):
    """`play`: the robot opens a world of the guessing session and plays each snippet in
    it, so the session's state stream shows the arm following the snippet's joints; the
    world is closed when the session is done."""

    from protocols.messages import SCENE_REPLY, STATE
    from tests.services.conftest import Inbox

    client = GuessingClient(zsession, "pablo", "watch")
    states = Inbox(zsession, keys.session_key("pablo", "watch", "state"))
    started = client.start(seed=0, queries=2, play=True)
    snippet = started["snippet"]
    end = np.array(snippet["joints"][-1])
    start = np.array(snippet["joints"][0])
    assert np.abs(end - start).max() > 0.1  # the snippet moves the arm

    def near_the_end(payload: bytes):
        state = STATE.parse(payload)
        return state if np.abs(np.array(state["joints"]) - end).max() < 0.05 else None

    # the world opens (a second or more), then the motion plays in its time
    reached = states.wait(near_the_end, timeout=30.0 + snippet["stop_s"])
    assert reached["clock"] == "real"
    scene = query(zsession, keys.session_key("pablo", "watch", "scene"), b"", SCENE_REPLY)
    assert scene["scene"] == started["scene"]  # the world a viewer draws is the one guessed in
    reply = client.guess(snippet["query"], goal=0)
    reply = client.guess(reply["snippet"]["query"], goal=0)
    assert reply["done"]
    deadline = time.monotonic() + 20.0
    while time.monotonic() < deadline:  # the world is closed once the session is done
        try:
            query(zsession, keys.session_key("pablo", "watch", "scene"), b"", SCENE_REPLY)
        except ProtocolError as error:
            assert error.code == "unknown_session"
            break
        time.sleep(0.2)
    else:
        raise AssertionError("the guessing session's world is still open")


def _assist_guess(services, *args: str, answers: str) -> subprocess.CompletedProcess:
    endpoints = [a for e in services.client_endpoints() for a in ("-e", e)]
    return subprocess.run(
        [sys.executable, "-m", "cli", "guess", *args, *endpoints],
        input=answers,
        capture_output=True,
        text=True,
        timeout=180,
    )


def test_assist_guess_takes_a_persons_answers_from_the_terminal(services, zsession):
    """A person at a terminal: a bad answer asked again, a goal, not sure, then q: two
    answers stored, and the command says so."""
    result = _assist_guess(services, "--user", "terry", "--queries", "5", answers="x\n2\nn\nq\n")
    assert result.returncode == 0, result.stderr
    assert "type 1-" in result.stdout and "Stopped" in result.stdout
    assert "assist view --user terry" in result.stdout  # where to watch the robot play them
    assert len(_history(zsession, "terry")) == 2


def test_assist_guess_press_when_sure(services, zsession):
    """--press: Enter while the motion plays, then the goal; pressed early, so the time
    stored is short of the motion's end."""
    import os

    result = _assist_guess(
        services, "--user", "tess", "--queries", "2", "--press", answers="\n1\n\n3\n"
    )
    assert result.returncode == 0, result.stderr
    assert "Done: 2 answers" in result.stdout
    with Store(os.environ["ASSIST_DB"]) as store:
        guesses = store.guesses("tess")
    assert [g["answer"] for g in guesses] == [0, 2]
    assert all(0.0 <= g["pressed_at"] < 1.0 for g in guesses)  # at once, not at the end


def test_a_legibility_service_whose_worker_dies_withdraws_its_token_and_exits_1(
    tmp_path, monkeypatch
):
    """The store failing under the worker (at a session's start, reading the user's
    guesses): the start gets no reply (to be sent again), the token goes, serve exits 1."""

    def broken(*args, **kwargs):
        raise sqlite3.OperationalError("disk I/O error")

    monkeypatch.setattr(legibility, "built_in_a_process", lambda *_: None)  # the store fails first
    monkeypatch.setattr(Store, "users", broken)
    db = str(tmp_path / "l.db")
    with served_in_a_thread(legibility.serve, "legibility", db) as (zs, server, exits):
        with pytest.raises(ProtocolError) as info:
            query(
                zs,
                keys.session_key("lars", "g1", "guessing"),
                GUESSING_START.dump(seed=0),
                GUESSING_STARTED,
                timeout=10.0,
            )
        assert info.value.code == "unavailable"  # no reply at all: to be sent again
        server.join(timeout=10)
        assert exits == [1]
        assert "legibility" not in alive_services(zs, timeout=0.5)


@pytest.mark.parametrize("failure", ["a folder", "sqlite3.Error"])
def test_a_store_that_cannot_be_opened_is_a_clear_refusal_to_start(
    tmp_path, monkeypatch, caplog, failure
):
    """A store file that sqlite cannot open (a folder where the file should be), or any
    sqlite3.Error while the store opens: exit 1, the reason the last line logged, and no
    Zenoh session left open."""
    db = tmp_path / "a-folder.db"
    db.mkdir()
    if failure == "sqlite3.Error":

        def broken(*args, **kwargs):
            raise sqlite3.OperationalError("disk I/O error")

        monkeypatch.setattr(store_worker, "Store", broken)
    with caplog.at_level(logging.ERROR, "assist"), pytest.raises(SystemExit) as info:
        legibility.serve(zenoh_config(), threading.Event(), db=str(db))
    assert info.value.code == 1
    last = caplog.records[-1].getMessage()
    reason = "disk I/O error" if failure == "sqlite3.Error" else "unable to open database file"
    assert last.startswith("service=legibility refused to start: ") and last.endswith(reason)
    if failure == "a folder":
        assert str(db) in last


def test_a_new_user_starts_from_the_population_prior_fitted_on_the_store(tmp_path):
    """Two users' guesses, a prior fitted on them (`assist eval --kind observer
    --fit-prior`); a new user's versions say they began from it, an old one's do not."""
    from services.population import fit_prior
    from tests.services.test_population import _guesses

    db = str(tmp_path / "p.db")
    with Store(db) as store:
        _guesses(store, "ann", 4, 0)
        _guesses(store, "bo", 4, 1)
        assert fit_prior(store)["version"] == 1
    with served_in_a_thread(legibility.serve, "legibility", db) as (zs, _, _):
        for user in ("dee", "ann"):
            client = GuessingClient(zs, user, "g1")
            started = client.start(seed=0, queries=1, play=False)
            client.guess(started["snippet"]["query"], goal=0)
        dee = query(zs, keys.observer_model_key("dee", "current"), b"", MODEL)
        ann = query(zs, keys.observer_model_key("ann", "current"), b"", MODEL)
        for forged in ("assist/v1/@population/model/observer/current", "assist/v1/@population"):
            with pytest.raises((ProtocolError, zenoh.ZError)):  # not a user: not on the wire
                query(zs, forged, b"", MODEL, timeout=2.0)
    assert dee["version"] == 1 and dee["params"]["prior_version"] == 1
    assert ann["version"] == 5 and ann["params"]["prior_version"] is None


def test_a_probe_plays_one_motion_to_its_goal_and_learns_nothing(zsession):
    """A held-out probe: the motion to the goal asked for (legible for the user's observer
    model, or predictable), whole, answered once with its time; no guess is stored and no
    version made; its bad answers are refused as a press session's are."""
    import os

    observer = draw_observers(1, seed=5)[0]
    run_simulated_guesser(
        GuessingClient(zsession, "pat", "l1"), observer, 0, 3, np.random.default_rng(1)
    )
    shown = {}
    for motion in ("predictable", "legible"):
        client = GuessingClient(zsession, "pat", f"probe-{motion}")
        started = client.start(seed=7, probe={"motion": motion, "goal": 1}, play=False)
        snippet = started["snippet"]
        assert started["queries"] == 1 and started["model_version"] == 3
        assert snippet["press"] and snippet["query"] == 0
        end = np.asarray(snippet["positions"][-1])
        goals = [np.asarray(o["grasps"][0]["position"]) for o in started["scene"]["objects"]]
        assert int(np.argmin([np.linalg.norm(end - g) for g in goals])) == 1  # to its goal
        for kwargs, code in (
            ({"goal": 0}, "wrong_schema"),  # no pressed_at
            ({"goal": 0, "pressed_at": snippet["stop_s"] + 0.1}, "out_of_range"),
            ({"goal": len(goals), "pressed_at": 0.1}, "out_of_range"),
        ):
            with pytest.raises(ProtocolError) as info:
                client.guess(0, **kwargs)
            assert info.value.code == code, kwargs
        with pytest.raises(ProtocolError) as info:
            client.guess(1, goal=0, pressed_at=0.1)
        assert info.value.code == "unknown_query"
        reply = client.guess(0, goal=1, pressed_at=snippet["stop_s"] / 2)
        assert reply["done"] and reply["model_version"] == 3
        with pytest.raises(ProtocolError) as info:  # answered once: the session is over
            client.guess(0, goal=1, pressed_at=0.1)
        assert info.value.code == "unknown_session"
        shown[motion] = np.asarray(snippet["approach"])
    # the predictable motion keeps the hand pointing down; the legible one shows a cue
    assert np.allclose(shown["predictable"][:, 2], shown["predictable"][0, 2], atol=0.05)
    assert not np.allclose(shown["legible"], shown["predictable"][:1], atol=0.05)
    with Store(os.environ["ASSIST_DB"]) as store:
        assert len(store.guesses("pat")) == 3  # the probes' answers were not learned from
    with pytest.raises(ProtocolError) as info:
        GuessingClient(zsession, "pat", "p9").start(seed=7, probe={"motion": "legible", "goal": 9})
    assert info.value.code == "out_of_range"
    with pytest.raises(ProtocolError) as info:
        GuessingClient(zsession, "pat", "p9").start(seed=7, probe={"motion": "wavy", "goal": 0})
    assert info.value.code == "out_of_range"


def test_every_new_user_s_legible_probe_is_played_within_the_arm_s_limits(zsession):
    """Seed 7's goal 2 from the start: a tilted approach past joint 2 at 0 and joint 6 near
    pi, where tracking swings joints 1 and 3 half a turn. For these users' first posterior
    samples it was refused (past the limits at twice as slow; a study's probe trial then
    failed). Tracked within the velocity limits and slowed only where a joint must swing,
    each is played within the limits, and it still reaches its goal."""
    from learners.motion.limits import check_motion, played_samples
    from services.legibility import PLAY_HZ
    from sim.panda import panda_limits

    limits = panda_limits()
    for user in ("p00000000", "p00000001", "p00000003"):
        client = GuessingClient(zsession, user, "probe")
        started = client.start(seed=7, probe={"motion": "legible", "goal": 2}, play=False)
        snippet = started["snippet"]
        times, joints = np.asarray(snippet["times"]), np.asarray(snippet["joints"])
        assert times[-1] < 2.0 * 2.6  # slowed, where at all, less than twice
        check_motion(*played_samples(times, joints, limits, PLAY_HZ), limits, user)
        end = np.asarray(snippet["positions"][-1])
        goals = [np.asarray(o["grasps"][0]["position"]) for o in started["scene"]["objects"]]
        assert int(np.argmin([np.linalg.norm(end - g) for g in goals])) == 2


def test_a_guessing_session_stopped_early_keeps_its_answers_and_ends(zsession):
    import os

    client = GuessingClient(zsession, "sid", "g1")
    started = client.start(seed=0, queries=5, play=False)
    client.guess(started["snippet"]["query"], goal=0)
    assert client.stop() == {"answered": 1}
    with pytest.raises(ProtocolError) as info:  # over: no more answers, no second stop
        client.stop()
    assert info.value.code == "unknown_session"
    with Store(os.environ["ASSIST_DB"]) as store:
        assert len(store.guesses("sid")) == 1
    GuessingClient(zsession, "sid", "g1").start(seed=0, queries=1, play=False)  # free again


def test_a_client_from_the_docs_alone_probes_and_stops_and_each_bad_message_is_refused(zsession):
    """The probe and the stop as docs/protocol.md gives them, in raw JSON: their bounds and
    another user's key refused with the documented codes, and nothing stored."""
    import json
    import os

    def ask(key: str, body: str, schema=GUESSING_STARTED):
        return query(zsession, key, body.encode(), schema, timeout=60)

    base = keys.session_key("olive", "p1", "guessing")
    start = '{"schema": "assist.guessing.start/1", "seed": 3, "play": false, "probe": %s}'
    for probe, code in (
        ('{"motion": "legible", "goal": 99}', "out_of_range"),
        ('{"motion": "legible", "goal": -1}', "out_of_range"),
        ('{"motion": "sideways", "goal": 0}', "out_of_range"),
        ('{"motion": "legible"}', "wrong_schema"),
        ('{"motion": "legible", "goal": 0, "x": 1}', "wrong_schema"),
        ('"legible"', "wrong_schema"),
        ('{"motion": "legible", "goal": NaN}', "not_finite"),
    ):
        with pytest.raises(ProtocolError) as info:
            ask(base, start % probe)
        assert info.value.code in (code, "malformed_json"), probe
    started = ask(base, start % '{"motion": "predictable", "goal": 0}')
    end = started["snippet"]["stop_s"]
    guess = keys.session_key("olive", "p1", "guess")
    with pytest.raises(ProtocolError) as info:  # another user's key: not theirs
        query(
            zsession,
            keys.session_key("mallory", "p1", "guess"),
            json.dumps(
                {"schema": "assist.guess/1", "query": 0, "goal": 0, "pressed_at": 0.1}
            ).encode(),
            GUESS_REPLY,
        )
    assert info.value.code == "unknown_session"
    for stop_body, code in (
        ("{", "malformed_json"),
        ('{"schema": "assist.guessing.stop/1", "x": 1}', "wrong_schema"),
    ):
        with pytest.raises(ProtocolError) as info:
            query(
                zsession, keys.session_key("olive", "p1", "stop"), stop_body.encode(), GUESS_REPLY
            )
        assert info.value.code == code
    answer = {"schema": "assist.guess/1", "query": 0, "goal": 0, "pressed_at": end}
    reply = query(zsession, guess, json.dumps(answer).encode(), GUESS_REPLY)
    assert reply["done"] and reply.get("model_version") is None  # made for the prior
    with Store(os.environ["ASSIST_DB"]) as store:
        assert "olive" not in store.users()  # a probe stores nothing


@pytest.mark.slow
def test_a_new_scenes_pool_is_built_while_another_users_guesses_go_on(zsession):
    """A guessing start on a scene never seen (its pool: 10-20 s to build) waits for the
    build off the worker; another user's guess, asked meanwhile, is answered first."""
    ready = GuessingClient(zsession, "gail", "g1").start(seed=0, queries=4, play=False)
    answered: dict[str, float] = {}

    def start_on_a_new_scene() -> None:
        GuessingClient(zsession, "hugh", "h1").start(seed=41, queries=2, play=False)
        answered["new scene"] = time.monotonic()

    builder = threading.Thread(target=start_on_a_new_scene)
    builder.start()
    time.sleep(1.0)  # the new scene's start is in; its build under way
    reply = GuessingClient(zsession, "gail", "g1").guess(ready["snippet"]["query"], goal=0)
    answered["guess"] = time.monotonic()
    assert not reply["done"]
    builder.join(180)
    assert answered.keys() == {"guess", "new scene"}  # the new scene's start answered too
    assert answered["guess"] < answered["new scene"]


def test_a_start_past_the_scenes_being_built_is_refused_over_quota(tmp_path, monkeypatch):
    """New scenes' pools are built one after another, at most MAX_BUILDS waiting: a start
    past them is told to try again (over_quota), not queued behind them."""
    monkeypatch.setattr(legibility, "MAX_BUILDS", 0)
    db = str(tmp_path / "q.db")
    with (
        served_in_a_thread(legibility.serve, "legibility", db) as (zs, _, _),
        pytest.raises(ProtocolError) as refused,
    ):
        GuessingClient(zs, "ivy", "i1").start(seed=43, queries=1, play=False)
    assert refused.value.code == "over_quota"


def test_one_users_slow_choice_holds_nobody_elses_guess_and_its_own_session_waits(
    tmp_path, monkeypatch
):
    """The next snippet is chosen off the worker: while one user's choice is held, another
    user's guess is answered, and a guess in the held session (nothing shown yet) is refused
    as unknown_query; once released, the held start is answered with its snippet."""
    entered, release = threading.Event(), threading.Event()
    choose = legibility.LegibilityService._next

    def held(service, running):
        if running.user == "sam":
            entered.set()
            release.wait(20)
        return choose(service, running)

    monkeypatch.setattr(legibility.LegibilityService, "_next", held)
    db = str(tmp_path / "choose.db")
    with served_in_a_thread(legibility.serve, "legibility", db) as (zs, _, _):
        quinn = GuessingClient(zs, "quinn", "q1")
        first = quinn.start(seed=0, queries=3, play=False)
        sam, started = GuessingClient(zs, "sam", "s1"), {}
        starting = threading.Thread(
            target=lambda: started.update(sam.start(seed=0, queries=3, play=False))
        )
        starting.start()
        assert entered.wait(30)
        reply = quinn.guess(first["snippet"]["query"], goal=0)
        assert not reply["done"] and "snippet" in reply and not started
        with pytest.raises(ProtocolError) as refused:
            sam.guess(0, goal=0)
        assert refused.value.code == "unknown_query"
        release.set()
        starting.join(30)
        assert started["snippet"]["query"] >= 0
