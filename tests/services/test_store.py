import json
import os
import signal
import socket
import sqlite3
import subprocess
import sys

import numpy as np
import pytest
from sqlite_utils import Database

from services.migrations import migrations
from services.store import Store, StoreError, StoreLocked


def make_demo(rng, ticks=50, goals=3, user="alice", episode=0) -> dict:
    posterior = rng.random((ticks, goals))
    posterior /= posterior.sum(axis=1, keepdims=True)
    return {
        "demo_id": f"{user}-s1-{episode}",
        "user": user,
        "session": "s1",
        "episode": episode,
        "outcome": "closed",
        "at_goal": 1,
        "ticks": ticks,
        "dt": 0.01,
        "arbitration": "timid",
        "clock": "sim",
        "goals": [f"object{i}" for i in range(goals)],
        "scene": {"seed": 1, "objects": []},
        "model_version": None,
        "time": (np.arange(ticks) * 0.01).tolist(),
        "position": rng.normal(size=(ticks, 3)).tolist(),
        "orientation": rng.normal(size=(ticks, 4)).tolist(),
        "user_twist": rng.normal(size=(ticks, 6)).tolist(),
        "command_twist": rng.normal(size=(ticks, 6)).tolist(),
        "posterior": posterior.tolist(),
        "alpha": rng.random(ticks).tolist(),
    }


@pytest.fixture
def store(tmp_path):
    with Store(tmp_path / "assist.db") as s:
        yield s


def test_a_fresh_file_gets_the_whole_schema_in_wal_mode(store):
    assert store.db.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
    tables = {"users", "sessions", "demos", "models", "current_models", "guesses", "feedback"}
    assert tables <= set(store.db.table_names())
    assert [m.name for m in migrations.applied(store.db)] == [
        "m001_initial",
        "m002_demo_weight",
        "m003_demo_scene",
        "m004_session_records",
        "m005_demo_ids",
        "m006_every_demo_kept",
        "m007_guesses",
        "m008_feedback",
        "m009_record_links",
        "m010_camera",
        "m011_trial",
    ]


def test_migrating_from_the_previous_schema_keeps_the_data(tmp_path):
    path = tmp_path / "old.db"
    db = Database(path)
    migrations.apply(db, stop_before="m002_demo_weight")
    db["users"].insert({"name": "bob", "created_at": "then"})
    db["demos"].insert(
        {
            "user": "bob",
            "session": "s",
            "episode": 0,
            "outcome": "closed",
            "ticks": 0,
            "goals": "[]",
            "shapes": "{}",
            "data": b"",
        }
    )
    db.close()
    with Store(path) as store:
        (row,) = store.db["demos"].rows
        assert row["user"] == "bob" and row["weight"] == 1.0 and row["weight_reason"] == ""
        assert row["scene"] is None and row["demo_id"] is None
        assert store.users() == ["bob"]


def test_a_demo_stored_and_read_back_is_identical(store, rng):
    demo = make_demo(rng)
    row_id, version = store.add_demo(demo, weight=0.5, reason="fought the command")
    assert version is None
    back = store.demo(row_id)
    for key, value in demo.items():
        assert back[key] == value, key
    assert back["weight"] == 0.5 and back["weight_reason"] == "fought the command"
    size = len(store.db.execute("SELECT data FROM demos").fetchone()[0])
    assert size < 8 * 50 * 29  # compressed below the raw float64s


def test_bad_demos_are_refused_and_nothing_is_stored(store, rng):
    demo = make_demo(rng)
    demo["position"][3][1] = float("nan")
    with pytest.raises(StoreError, match="NaN"):
        store.add_demo(demo)
    empty = make_demo(rng, ticks=0)
    with pytest.raises(StoreError, match="empty"):
        store.add_demo(empty)
    short = make_demo(rng)
    short["alpha"] = short["alpha"][:-1]
    with pytest.raises(StoreError, match="rows"):
        store.add_demo(short)
    robot = make_demo(rng)  # the optional robot's part is held to the same rules
    robot["robot_twist"] = np.zeros((len(robot["alpha"]) - 1, 6)).tolist()
    with pytest.raises(StoreError, match="rows"):
        store.add_demo(robot)
    robot["robot_twist"] = np.full((len(robot["alpha"]), 6), np.nan).tolist()
    with pytest.raises(StoreError, match="NaN"):
        store.add_demo(robot)
    assert store.db["demos"].count == 0
    robot["robot_twist"] = np.ones((len(robot["alpha"]), 6)).tolist()
    assert store.demo(store.add_demo(robot)[0])["robot_twist"] == robot["robot_twist"]


def test_model_versions_history_and_rollback(store):
    assert store.save_model("alice", "goal-weights", {"w": [1.0, 0.0]}, {"n": 1}) == 1
    assert store.save_model("alice", "goal-weights", {"w": [0.5, 0.5]}, {"n": 2}) == 2
    assert store.model("alice", "goal-weights")["params"] == {"w": [0.5, 0.5]}
    store.rollback("alice", "goal-weights", 1)
    current = store.model("alice", "goal-weights")
    assert current["version"] == 1 and current["current"]
    assert [m["version"] for m in store.history("alice")] == [1, 2]
    assert store.save_model("alice", "goal-weights", {"w": [0.2, 0.8]}, {}) == 3
    with pytest.raises(StoreError, match="unknown user"):
        store.model("nobody", "goal-weights")
    with pytest.raises(StoreError, match="version 9"):
        store.rollback("alice", "goal-weights", 9)


def test_a_failed_write_leaves_the_old_version_whole(store):
    store.save_model("carol", "goal-weights", {"w": [1.0]}, {})
    with pytest.raises(ValueError):
        store.save_model("carol", "goal-weights", {"w": [float("nan")]}, {})
    conn = store.db.conn
    row = {
        "user": "carol",
        "kind": "goal-weights",
        "version": 2,
        "params": "{}",
        "metrics": "{}",
        "created_at": "now",
    }
    with pytest.raises(sqlite3.IntegrityError), store._transaction() as tx:
        store._insert(tx, "models", row)
        store._insert(tx, "models", row)  # the same key again: the first insert must go too
    assert [m["version"] for m in store.history("carol")] == [1]
    assert store.model("carol", "goal-weights")["version"] == 1
    assert conn.execute("PRAGMA integrity_check").fetchone()[0] == "ok"


def test_a_second_process_sees_the_first_ones_model(tmp_path):
    path = tmp_path / "shared.db"
    with Store(path) as store:
        store.save_model("dave", "goal-weights", {"w": [0.3, 0.7]}, {"acc": 0.9})
        code = (
            "import json, sys; from services.store import Store; "
            "print(json.dumps(Store(sys.argv[1]).model('dave', 'goal-weights')['params']))"
        )
        out = subprocess.run(
            [sys.executable, "-c", code, str(path)],
            capture_output=True,
            text=True,
            timeout=60,
            check=True,
        )
        assert json.loads(out.stdout) == {"w": [0.3, 0.7]}


def test_the_models_command(tmp_path, rng):
    path = tmp_path / "cli.db"
    with Store(path) as store:
        store.save_model("erin", "goal-weights", {"w": [1.0]}, {"acc": 0.5})
        store.save_model("erin", "goal-weights", {"w": [0.9]}, {"acc": 0.7})
        store.add_demo(make_demo(rng, user="erin"))
    cli = [sys.executable, "-m", "cli", "models", "--db", str(path)]

    def run(*args):
        return subprocess.run([*cli, *args], capture_output=True, text=True, timeout=60)

    listing = run("list", "--json")
    assert listing.returncode == 0 and json.loads(listing.stdout)[0]["version"] == 2
    table = run("list").stdout.splitlines()
    assert table[0].split()[:4] == ["user", "kind", "version", "made"]
    assert table[1].split()[:3] == ["erin", "goal-weights", "v2"] and "{" not in table[1]
    history = run("history", "--user", "erin").stdout
    assert "  erin" in history and "* erin" in history and "{" not in history
    assert run("rollback", "--user", "erin", "--version", "1").returncode == 0
    assert json.loads(run("show", "--user", "erin").stdout)["version"] == 1
    export = json.loads(run("export", "--user", "erin").stdout)
    assert len(export["models"]) == 2 and len(export["demos"]) == 1
    missing = run("show", "--user", "nobody")
    assert missing.returncode == 1 and "unknown user 'nobody'" in missing.stderr


def test_reading_commands_never_create_a_store(tmp_path, monkeypatch):
    """A mistyped --db (or $ASSIST_DB) is a one-line error naming the path and what chose
    it, exit 1, and leaves no file behind."""
    typo = tmp_path / "nope.db"
    commands = (
        ["models", "list"],
        ["models", "history", "--user", "x"],
        ["feedback", "--user", "x", "--no-plot"],
        ["eval"],
        ["export", "--out", str(tmp_path / "out")],
    )
    for command in commands:
        result = subprocess.run(
            [sys.executable, "-m", "cli", *command, "--db", str(typo)],
            capture_output=True,
            text=True,
            timeout=60,
        )
        assert result.returncode == 1, command
        assert result.stderr.strip().splitlines() == [
            f"assist {command[0]}: {typo} does not exist (given by --db); stores are made by "
            "`assist up`, `assist demo` and `assist simulate`"
        ], command
        assert not list(tmp_path.iterdir()), command
    env = {**os.environ, "ASSIST_DB": str(typo)}
    result = subprocess.run(
        [sys.executable, "-m", "cli", "models", "list"],
        capture_output=True,
        text=True,
        timeout=60,
        env=env,
    )
    assert result.returncode == 1 and "(from $ASSIST_DB)" in result.stderr
    assert not typo.exists()


def test_lock_files_are_there_only_while_held(tmp_path):
    path = tmp_path / "locks.db"
    with Store(path, writer=True):
        assert [p.name for p in tmp_path.glob("*.lock")] == ["locks.db-writer.lock"]
        with pytest.raises(StoreLocked, match="is already written by pid"):
            Store(path, writer=True)
    with Store(path, writer=True, role="legibility"), Store(path):
        pass
    assert not list(tmp_path.glob("*.lock"))


WRITER = """
import sys
from services.store import Store
store = Store(sys.argv[1])
print("ready", flush=True)
n = 0
while True:
    n += 1
    store.save_model("kim", "goal-weights", {"weights": [n * 0.001] * 6, "n": n},
                     {"demos": n, "update_ms": 1.0})
"""


def test_killing_a_writer_mid_update_leaves_the_store_whole(tmp_path):
    """20 times: SIGKILL a process that is writing model versions as fast as it can; the
    file stays consistent and the latest version is complete."""
    import signal
    import time

    path = tmp_path / "killed.db"
    rng = np.random.default_rng(7)
    last = 0
    for _ in range(20):
        proc = subprocess.Popen(
            [sys.executable, "-c", WRITER, str(path)], stdout=subprocess.PIPE, text=True
        )
        assert proc.stdout.readline().strip() == "ready"
        time.sleep(float(rng.uniform(0.01, 0.1)))
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        with Store(path) as store:
            assert store.db.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
            model = store.model("kim", "goal-weights")
            assert model["version"] >= last and model["current"]
            n = model["params"]["n"]
            assert model["params"]["weights"] == [n * 0.001] * 6 and model["metrics"]["demos"] == n
            versions = [m["version"] for m in store.history("kim")]
            assert versions == list(range(1, len(versions) + 1))
            last = model["version"]


OPENER = """
import sys
from services.store import Store
for line in sys.stdin:
    try:
        Store(line.strip()).close()
        print("ok", flush=True)
    except Exception as exc:
        print(type(exc).__name__, exc, flush=True)
"""


def test_two_processes_opening_a_new_store_at_once_both_succeed(tmp_path):
    """20 times: two processes, each told the same new file's name at the same instant."""
    procs = [
        subprocess.Popen(
            [sys.executable, "-c", OPENER], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True
        )
        for _ in range(2)
    ]
    try:
        for n in range(20):
            path = tmp_path / f"new-{n}.db"
            for proc in procs:
                proc.stdin.write(f"{path}\n")
            for proc in procs:
                proc.stdin.flush()
            assert [proc.stdout.readline().strip() for proc in procs] == ["ok", "ok"], n
            with Store(path) as store:
                assert migrations.pending(store.db) == [] and migrations.applied(store.db)
    finally:
        for proc in procs:
            proc.stdin.close()
            proc.wait(timeout=30)


HOLDER = """
import sys
from services.store import Store
store = Store(sys.argv[1], writer=True)
print("holding", flush=True)
sys.stdin.read()
"""


def test_one_writer_per_store_and_the_second_is_told_who_holds_it(tmp_path):
    path = tmp_path / "one.db"
    holder = subprocess.Popen(
        [sys.executable, "-c", HOLDER, str(path)],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert holder.stdout.readline().strip() == "holding"
        with pytest.raises(StoreLocked) as info:
            Store(path, writer=True)
        assert str(info.value) == (
            f"{path} is already written by pid {holder.pid} on host {socket.gethostname()}"
        )
        with Store(path) as reader:  # readers are not writers
            assert reader.users() == []
    finally:
        holder.send_signal(signal.SIGKILL)  # a dead holder's lock goes with it
        holder.wait()
    first = Store(path, writer=True)
    with pytest.raises(StoreLocked, match=f"by pid {os.getpid()} on host"):
        Store(path, writer=True)  # another Store of this process is another writer too
    first.close()
    Store(path, writer=True).close()


def test_a_demo_id_is_stored_once_with_the_one_version_it_made(store, rng):
    demo = make_demo(rng, user="gus")
    model = ("goal-weights", {"w": [0.4, 0.6]}, {"demos": 1})
    row_id, version = store.add_demo(demo, weight=1.0, model=model)
    assert version == 1 and store.has_demo("gus-s1-0") and not store.has_demo("gus-s1-1")
    again = dict(demo, outcome="ended")  # re-sent: the same id, whatever the body says
    assert store.add_demo(again, weight=1.0, model=model) == (row_id, None)
    assert [m["version"] for m in store.history("gus")] == [1]
    assert [(d["demo_id"], d["outcome"]) for d in store.demos("gus")] == [("gus-s1-0", "closed")]


def test_a_session_name_used_again_keeps_both_sessions_and_their_demos(store, rng):
    def record(started_at: str, outcome: str | None = None) -> dict:
        return {
            "user": "hal",
            "session": "s1",
            "seed": 0,
            "difficulty": "easy",
            "arbitration": "timid",
            "policy": "straight",
            "clock": "sim",
            "started_at": started_at,
            "ended_at": None if outcome is None else started_at,
            "outcome": outcome,
            "episodes": 1,
            "scene": {"seed": 0},
        }

    store.record_session(record("2026-01-01T00:00:00"))
    store.record_session(record("2026-01-01T00:00:00", "ended"))  # its end completes it
    first = make_demo(rng, user="hal")
    again = dict(make_demo(rng, user="hal"), demo_id="hal-s1-0-again")  # same episode key
    store.add_demo(first)
    store.record_session(record("2026-01-02T00:00:00"))  # the name again, a new session
    store.add_demo(again)
    assert [d["demo_id"] for d in store.demos("hal")] == ["hal-s1-0", "hal-s1-0-again"]
    assert [(s["started_at"], s["outcome"]) for s in store.sessions("hal")] == [
        ("2026-01-01T00:00:00", "ended"),
        ("2026-01-02T00:00:00", None),
    ]
    assert [d["session_started_at"] for d in store.demos("hal")] == [
        "2026-01-01T00:00:00",
        "2026-01-02T00:00:00",
    ]


def test_a_demo_and_its_version_are_stored_together_or_not_at_all(store, rng, monkeypatch):
    bad = ("goal-weights", {"w": [float("nan")]}, {})
    with pytest.raises(ValueError):
        store.add_demo(make_demo(rng, user="hal"), model=bad)

    def crash(*args, **kwargs):
        raise sqlite3.OperationalError("disk I/O error")

    monkeypatch.setattr(store, "_new_version", crash)
    with pytest.raises(sqlite3.OperationalError):
        store.add_demo(make_demo(rng, user="hal"), model=("goal-weights", {"w": [1.0]}, {}))
    assert not store.has_demo("hal-s1-0") and store.db["demos"].count == 0


def test_each_writer_role_has_its_own_lock(tmp_path):
    path = tmp_path / "roles.db"
    goals = Store(path, writer=True)
    observers = Store(path, writer=True, role="legibility")  # another role: allowed
    with pytest.raises(StoreLocked):
        Store(path, writer=True, role="legibility")
    with pytest.raises(ValueError, match="unknown writer role"):
        Store(path, writer=True, role="anyone")
    observers.close()
    goals.close()


def _guess(index: int, **changes) -> dict:
    guess = {
        "user": "gail",
        "session": "g1",
        "query_index": index,
        "query": {"goal": 1, "stop": 0.35},
        "features": [[0.0, 0.1, -0.2], [0.3, 0.0, 0.0]],
        "answer": 1,
        "confidence": 0.8,
        "pressed_at": None,
    }
    return {**guess, **changes}


def test_a_guess_and_the_observer_version_it_made_are_stored_together(store):
    version = store.add_guess(_guess(4), {"weights": [0.5, 0.3, 0.2], "guesses": 1}, {})
    assert version == 1
    assert store.model("gail", "observer")["params"]["guesses"] == 1
    (stored,) = store.guesses("gail")
    assert stored["query"] == {"goal": 1, "stop": 0.35}
    assert stored["features"] == _guess(4)["features"] and stored["model_version"] == 1
    with pytest.raises(sqlite3.IntegrityError):  # one answer per query of a session
        store.add_guess(_guess(4), {"guesses": 2}, {})
    for bad in (_guess(5, confidence=float("nan")), _guess(6, features=[[float("inf")] * 3])):
        with pytest.raises(StoreError, match="finite"):
            store.add_guess(bad, {"guesses": 2}, {})
    assert len(store.guesses("gail")) == 1 and len(store.history("gail", "observer")) == 1
    assert store.export("gail")["guesses"][0]["query_index"] == 4


def feedback_of(demo: dict, settled_at: float = 0.4) -> dict:
    """A feedback body for a stored demo, as the goal-learner makes one."""
    from learners.training.coaching import report
    from learners.training.transparency import Scores

    posterior = np.asarray(demo["posterior"])
    scores = Scores(settled_at, 0.5, 0.1, 0.7)
    body = report(
        1,
        tuple(demo["goals"]),
        np.asarray(demo["time"]),
        posterior,
        scores,
        scores,
        scores,
        None,
        [],
    )
    ids = ("user", "session", "episode", "demo_id")
    return {**body, **{k: demo[k] for k in ids}, "created_at": "2026-12-17T00:00:00+00:00"}


def test_feedback_is_stored_with_its_demo_or_not_at_all(store, rng):
    demo = make_demo(rng)
    feedback = feedback_of(demo)
    row_id, _ = store.add_demo(demo, feedback=feedback)
    assert store.feedback("alice") == [feedback]
    (row,) = store.db["feedback"].rows
    assert row["demo"] == row_id and row["demo_id"] == demo["demo_id"]
    assert row["settled_at"] == 0.4 and row["tip_kind"] == feedback["tip_kind"]
    assert store.export("alice")["feedback"] == [feedback]
    assert store.reference_settled("alice") == [feedback["reference"]["settled_at"]]
    second = make_demo(rng, episode=1)
    bad = feedback_of(second)
    bad["live"]["legibility"] = float("nan")
    with pytest.raises(ValueError):
        store.add_demo(second, feedback=bad)
    assert len(store.demos("alice")) == 1 and len(store.feedback("alice")) == 1
    assert store.feedback("nobody") == []


def test_a_demos_joints_and_opening_are_kept_and_older_demos_read_without_them(store, rng):
    demo = make_demo(rng)
    demo["joints"] = rng.normal(size=(50, 7)).tolist()
    demo["aperture"] = rng.random(50).tolist()
    row_id, _ = store.add_demo(demo)
    back = store.demo(row_id)
    assert back["joints"] == demo["joints"] and back["aperture"] == demo["aperture"]
    older = make_demo(rng, episode=1)  # as recorded before the columns were kept
    assert store.demo(store.add_demo(older)[0])["joints"] is None
    short = make_demo(rng, episode=2)
    short["joints"] = demo["joints"][:-1]
    with pytest.raises(StoreError, match="rows"):
        store.add_demo(short)
