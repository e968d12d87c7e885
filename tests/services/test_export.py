"""The store's episodes exported as LeRobot v3 and as CSV, read back field by field."""

import csv
import json
import subprocess
import sys

import numpy as np
import pyarrow.parquet as pq
import pytest

from services.export import INDICES, MAX_GOALS, VECTORS, belief_names, export_csv, export_lerobot
from services.store import Store
from tests.services.test_store import make_demo


def with_arm(demo: dict, rng) -> dict:
    ticks = demo["ticks"]
    return {
        **demo,
        "joints": rng.normal(size=(ticks, 7)).tolist(),
        "aperture": rng.uniform(0, 0.08, ticks).tolist(),
    }


@pytest.fixture
def store(tmp_path, rng):
    with Store(tmp_path / "assist.db") as s:
        s.add_demo(with_arm(make_demo(rng, ticks=40, goals=3, user="ann"), rng))
        s.add_demo(with_arm(make_demo(rng, ticks=25, goals=5, user="ann", episode=1), rng))
        s.add_demo(with_arm(make_demo(rng, ticks=30, goals=4, user="bob"), rng))
        s.add_demo(make_demo(rng, ticks=10, user="bob", episode=1))  # no joints: left out
        yield s


def test_a_lerobot_export_reads_back_field_by_field(store, tmp_path):
    out = tmp_path / "dataset"
    done = export_lerobot(store, out)
    assert (done.episodes, done.frames, done.left_out) == (3, 95, 1)
    demos = [d for u in ("ann", "bob") for d in store.demos(u) if d["joints"] is not None]
    data = pq.read_table(out / "data/chunk-000/file-000.parquet").to_pydict()
    episodes = pq.read_table(out / "meta/episodes/chunk-000/file-000.parquet").to_pydict()
    tasks = pq.read_table(out / "meta/tasks.parquet").to_pydict()
    info = json.loads((out / "meta/info.json").read_text())
    stats = json.loads((out / "meta/stats.json").read_text())
    assert info["codebase_version"] == "v3.0" and info["fps"] == 100
    assert (info["total_episodes"], info["total_frames"]) == (3, 95)
    assert info["splits"] == {"train": "0:3"}
    assert info["data_path"] == "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
    assert set(info["features"]) == set(data)
    assert data["index"] == list(range(95))
    for k, demo in enumerate(demos):
        start, end = episodes["dataset_from_index"][k], episodes["dataset_to_index"][k]
        assert end - start == demo["ticks"] == episodes["length"][k]
        assert episodes["demo_id"][k] == demo["demo_id"] and episodes["user"][k] == demo["user"]
        rows = slice(start, end)
        state = np.array(data["observation.state"][rows])
        np.testing.assert_allclose(state[:, :7], demo["joints"], rtol=1e-6, atol=1e-6)
        np.testing.assert_allclose(state[:, 7:10], demo["position"], rtol=1e-6, atol=1e-6)
        np.testing.assert_allclose(state[:, 10:14], demo["orientation"], rtol=1e-6, atol=1e-6)
        np.testing.assert_allclose(state[:, 14], demo["aperture"], rtol=1e-6, atol=1e-7)
        np.testing.assert_allclose(
            data["action"][rows], demo["command_twist"], rtol=1e-6, atol=1e-6
        )
        np.testing.assert_allclose(
            data["user_input"][rows], demo["user_twist"], rtol=1e-6, atol=1e-6
        )
        belief = np.array(data["belief"][rows])
        goals = len(demo["goals"])
        np.testing.assert_allclose(belief[:, :goals], demo["posterior"], rtol=1e-6, atol=1e-7)
        assert belief.shape[1] == MAX_GOALS and not belief[:, goals:].any()
        np.testing.assert_allclose(np.ravel(data["alpha"][rows]), demo["alpha"], rtol=1e-6)
        times = np.asarray(demo["time"])
        np.testing.assert_allclose(data["timestamp"][rows], times - times[0], atol=1e-6)
        assert data["frame_index"][rows] == list(range(demo["ticks"]))
        assert set(data["episode_index"][rows]) == {k}
        (task,) = {tasks["task"][t] for t in data["task_index"][rows]}
        assert task == f"pick up {demo['goals'][demo['at_goal']]}" == episodes["tasks"][k][0]
    assert stats["action"]["count"] == [95] and len(stats["observation.state"]["mean"]) == 15


def test_each_episode_carries_what_its_belief_indices_mean_and_its_statistics(store, tmp_path):
    out = tmp_path / "dataset"
    export_lerobot(store, out)
    demos = [d for u in ("ann", "bob") for d in store.demos(u) if d["joints"] is not None]
    data = pq.read_table(out / "data/chunk-000/file-000.parquet").to_pydict()
    episodes = pq.read_table(out / "meta/episodes/chunk-000/file-000.parquet").to_pydict()
    info = json.loads((out / "meta/info.json").read_text())
    stats = json.loads((out / "meta/stats.json").read_text())
    assert episodes["goal_names"] == [d["goals"] for d in demos]  # 3, 5 and 4 objects
    # object0-2 are in every episode at the same index; index 3 is in two, 4 in one
    assert info["features"]["belief"]["names"] == [
        "object0",
        "object1",
        "object2",
        *(f"goal{k}" for k in range(3, MAX_GOALS)),
    ]
    for k, demo in enumerate(demos):
        rows = slice(episodes["dataset_from_index"][k], episodes["dataset_to_index"][k])
        for name in (*VECTORS, "timestamp", *INDICES):
            values = np.asarray(data[name][rows], dtype=float).reshape(demo["ticks"], -1)
            assert episodes[f"stats/{name}/count"][k] == [demo["ticks"]]
            for stat in ("min", "max", "mean", "std"):
                expected = getattr(values, stat)(axis=0)
                np.testing.assert_allclose(episodes[f"stats/{name}/{stat}"][k], expected)
        state = np.asarray(data["observation.state"][rows], dtype=float)
        np.testing.assert_allclose(
            state[:, :7].mean(axis=0), np.mean(demo["joints"], axis=0), atol=1e-6
        )
    # the dataset's stats are the episodes' pooled
    counts = np.array([c[0] for c in episodes["stats/action/count"]])
    means = np.array(episodes["stats/action/mean"])
    np.testing.assert_allclose(stats["action"]["mean"], counts @ means / counts.sum(), rtol=1e-6)
    np.testing.assert_allclose(stats["action"]["max"], np.max(episodes["stats/action/max"], axis=0))


def test_belief_names_are_objects_only_where_every_episode_agrees():
    assert belief_names([["mug", "box"], ["mug", "box"]])[:3] == ("mug", "box", "goal2")
    assert belief_names([["mug", "box"], ["mug", "can", "box"]])[:3] == ("mug", "goal1", "goal2")
    assert belief_names([]) == VECTORS["belief"]


def test_a_csv_export_has_a_row_per_frame_and_one_per_episode(store, tmp_path):
    done = export_csv(store, tmp_path / "csv", user="ann")
    assert (done.episodes, done.frames) == (2, 65)
    with (tmp_path / "csv" / "frames.csv").open() as f:
        frames = list(csv.DictReader(f))
    with (tmp_path / "csv" / "episodes.csv").open() as f:
        episodes = list(csv.DictReader(f))
    assert len(frames) == 65 and [e["ticks"] for e in episodes] == ["40", "25"]
    first = store.demos("ann")[0]
    assert float(frames[3]["action.vy"]) == pytest.approx(first["command_twist"][3][1])
    assert float(frames[3]["observation.state.joint2"]) == pytest.approx(first["joints"][3][1])


def test_export_refuses_what_it_cannot_do(store, tmp_path):
    assist = [sys.executable, "-m", "cli", "export"]
    db = str(store.path)

    def run(*args):
        return subprocess.run([*assist, *args], capture_output=True, text=True, timeout=120)

    missing = run("--db", str(tmp_path / "none.db"), "--out", str(tmp_path / "a"))
    assert missing.returncode == 1 and "does not exist" in missing.stderr
    unknown = run("--db", db, "--out", str(tmp_path / "b"), "--user", "nobody")
    assert unknown.returncode == 1 and "no user 'nobody'" in unknown.stderr
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "x").write_text("x")
    full = run("--db", db, "--out", str(tmp_path / "full"))
    assert full.returncode == 1 and "not empty" in full.stderr
    fine = run("--db", db, "--out", str(tmp_path / "c"), "--format", "csv")
    assert fine.returncode == 0 and "wrote 3 episodes, 95 frames" in fine.stdout
