"""The store's episodes as a dataset other tools read: the LeRobot dataset v3 layout, or CSV.

LeRobot v3 (written with pyarrow; the `lerobot` package does not install on this Python):

    meta/info.json                           codebase_version v3.0, fps, features, totals,
                                             chunks, the data path template, splits
    meta/tasks.parquet                       one row per task string (the index), task_index
    meta/episodes/chunk-000/file-000.parquet one row per episode: where its frames are,
                                             who, which session, which demo it was, what
                                             each belief index means (`goal_names`) and
                                             its statistics (`stats/<feature>/<stat>`)
    meta/stats.json                          min, max, mean, std, count of every feature
    data/chunk-000/file-000.parquet          one row per frame (one per assisted tick)

A frame: `observation.state` (the arm's 7 joints, the grasp point's position, the hand's
quaternion xyzw, the fingers' opening: 15 numbers), `action` (the blended twist the robot was
sent), `user_input` (the user's twist), `belief` (the posterior over the scene's goals, in
its object order, zero-padded to MAX_GOALS), `alpha`, and the required `timestamp` (s from
the episode's first tick), `frame_index`, `episode_index`, `index`, `task_index`. The task
string names the object the user took ("pick up object2"). Demos recorded before the arm's
joints were kept are left out, and counted.

Scenes are drawn anew per session, so belief index i is a different object from episode to
episode: each episode's `goal_names` lists the objects its indices refer to (the padding
has none), and info.json's `belief` names are those objects only where every episode agrees
(else `goal<i>`). Per-episode statistics are LeRobot v3's: min, max, mean, std and count of
every feature over the episode's frames, as meta/stats.json has them over all frames.
"""

from __future__ import annotations

import csv
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from services.store import Store

FPS = 100
MAX_GOALS = 8
CHUNKS_SIZE = 1000
DATA_PATH = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
EPISODES_PATH = "meta/episodes/chunk-000/file-000.parquet"
STATE_NAMES = (
    *(f"joint{k}" for k in range(1, 8)),
    "x",
    "y",
    "z",
    "qx",
    "qy",
    "qz",
    "qw",
    "aperture",
)
TWIST_NAMES = ("vx", "vy", "vz", "wx", "wy", "wz")
VECTORS = {  # feature -> its names
    "observation.state": STATE_NAMES,
    "action": TWIST_NAMES,
    "user_input": TWIST_NAMES,
    "belief": tuple(f"goal{k}" for k in range(MAX_GOALS)),
    "alpha": ("alpha",),
}
INDICES = ("frame_index", "episode_index", "index", "task_index")


@dataclass(frozen=True)
class Exported:
    episodes: int
    frames: int
    left_out: int  # demos without the arm's joints (recorded before they were kept)


def task_of(demo: dict) -> str:
    """What the episode did, in words: the object taken."""
    goal = demo["at_goal"]
    return "reach, no object taken" if goal is None else f"pick up {demo['goals'][goal]}"


def frames_of(demo: dict) -> dict[str, np.ndarray]:
    """A demo's frames as the dataset's vectors (rows: ticks)."""
    ticks = demo["ticks"]
    belief = np.zeros((ticks, MAX_GOALS))
    posterior = np.asarray(demo["posterior"], dtype=float).reshape(ticks, -1)
    belief[:, : posterior.shape[1]] = posterior[:, :MAX_GOALS]
    state = np.hstack(
        [
            np.asarray(demo["joints"], dtype=float).reshape(ticks, 7),
            np.asarray(demo["position"], dtype=float).reshape(ticks, 3),
            np.asarray(demo["orientation"], dtype=float).reshape(ticks, 4),
            np.asarray(demo["aperture"], dtype=float).reshape(ticks, 1),
        ]
    )
    time = np.asarray(demo["time"], dtype=float)
    return {
        "observation.state": state,
        "action": np.asarray(demo["command_twist"], dtype=float).reshape(ticks, 6),
        "user_input": np.asarray(demo["user_twist"], dtype=float).reshape(ticks, 6),
        "belief": belief,
        "alpha": np.asarray(demo["alpha"], dtype=float).reshape(ticks, 1),
        "timestamp": time - time[0],
    }


def _demos(store: Store, user: str | None, demo_ids=None) -> tuple[list[dict], int]:
    users = [user] if user is not None else store.users()
    demos = [d for u in users for d in store.demos(u)]
    if demo_ids is not None:
        demos = [d for d in demos if d.get("demo_id") in demo_ids]
    kept = [d for d in demos if d.get("joints") is not None]
    return kept, len(demos) - len(kept)


def export_lerobot(
    store: Store, out: Path, user: str | None = None, demo_ids: set[str] | None = None
) -> Exported:
    """Write the LeRobot v3 dataset of `user`'s episodes (every user's: None; only those of
    `demo_ids` where given: a study's) under `out`."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    demos, left_out = _demos(store, user, demo_ids)
    tasks = sorted({task_of(d) for d in demos})
    task_index = {t: k for k, t in enumerate(tasks)}
    columns: dict[str, list] = {name: [] for name in (*VECTORS, "timestamp", *INDICES)}
    episodes: dict[str, list] = {
        name: []
        for name in (
            "episode_index",
            "tasks",
            "length",
            "data/chunk_index",
            "data/file_index",
            "dataset_from_index",
            "dataset_to_index",
            "meta/episodes/chunk_index",
            "meta/episodes/file_index",
            "user",
            "session",
            "episode",
            "demo_id",
            "outcome",
            "arbitration",
            "model_version",
            "goal_names",
        )
    }
    index = 0
    for episode_index, demo in enumerate(demos):
        frames = frames_of(demo)
        ticks = demo["ticks"]
        for name in VECTORS:
            columns[name].append(frames[name].astype(np.float32))
        columns["timestamp"].append(frames["timestamp"].astype(np.float32))
        columns["frame_index"].append(np.arange(ticks, dtype=np.int64))
        columns["episode_index"].append(np.full(ticks, episode_index, dtype=np.int64))
        columns["index"].append(np.arange(index, index + ticks, dtype=np.int64))
        columns["task_index"].append(np.full(ticks, task_index[task_of(demo)], dtype=np.int64))
        for name in (*VECTORS, "timestamp", *INDICES):
            for stat, value in _feature_stats(columns[name][-1]).items():
                episodes.setdefault(f"stats/{name}/{stat}", []).append(value)
        for name, value in (
            ("episode_index", episode_index),
            ("tasks", [task_of(demo)]),
            ("length", ticks),
            ("data/chunk_index", 0),
            ("data/file_index", 0),
            ("dataset_from_index", index),
            ("dataset_to_index", index + ticks),
            ("meta/episodes/chunk_index", 0),
            ("meta/episodes/file_index", 0),
            ("user", demo["user"]),
            ("session", demo["session"]),
            ("episode", demo["episode"]),
            ("demo_id", demo.get("demo_id") or ""),
            ("outcome", demo["outcome"]),
            ("arbitration", demo["arbitration"]),
            ("model_version", demo.get("model_version")),
            ("goal_names", list(demo["goals"][:MAX_GOALS])),
        ):
            episodes[name].append(value)
        index += ticks
    arrays = {}
    for name in (*VECTORS, "timestamp", *INDICES):
        parts = columns[name]
        if name in VECTORS:
            width = len(VECTORS[name])
            flat = np.concatenate(parts) if parts else np.zeros((0, width), np.float32)
            arrays[name] = pa.FixedSizeListArray.from_arrays(pa.array(flat.reshape(-1)), width)
        else:
            arrays[name] = pa.array(np.concatenate(parts) if parts else np.zeros(0))
    (out / "data" / "chunk-000").mkdir(parents=True, exist_ok=True)
    (out / "meta" / "episodes" / "chunk-000").mkdir(parents=True, exist_ok=True)
    pq.write_table(pa.table(arrays), out / DATA_PATH.format(chunk_index=0, file_index=0))
    pq.write_table(pa.table(episodes), out / EPISODES_PATH)
    pq.write_table(
        pa.table({"task_index": pa.array(range(len(tasks)), pa.int64()), "task": tasks}),
        out / "meta" / "tasks.parquet",
    )
    names = {**VECTORS, "belief": belief_names(episodes["goal_names"])}
    _write_json(out / "meta" / "info.json", _info(len(demos), index, len(tasks), names))
    _write_json(out / "meta" / "stats.json", _stats(arrays))
    return Exported(len(demos), index, left_out)


def belief_names(goal_names: list[list[str]]) -> tuple[str, ...]:
    """The name of each belief index for the whole dataset: the object where every episode
    has the same one there, else `goal<i>`."""
    out = []
    for k, fallback in enumerate(VECTORS["belief"]):
        here = {names[k] if k < len(names) else None for names in goal_names}
        out.append(here.pop() if len(here) == 1 and None not in here else fallback)
    return tuple(out)


def _info(episodes: int, frames: int, tasks: int, names: dict[str, tuple[str, ...]]) -> dict:
    features = {
        name: {"dtype": "float32", "shape": [len(names[name])], "names": list(names[name])}
        for name in VECTORS
    }
    features["timestamp"] = {"dtype": "float32", "shape": [1], "names": None}
    features.update({name: {"dtype": "int64", "shape": [1], "names": None} for name in INDICES})
    return {
        "codebase_version": "v3.0",
        "robot_type": "panda",
        "total_episodes": episodes,
        "total_frames": frames,
        "total_tasks": tasks,
        "chunks_size": CHUNKS_SIZE,
        "data_files_size_in_mb": 100,
        "video_files_size_in_mb": 500,
        "fps": FPS,
        "splits": {"train": f"0:{episodes}"},
        "data_path": DATA_PATH,
        "video_path": None,
        "features": features,
    }


def _feature_stats(values: np.ndarray) -> dict[str, list]:
    """min, max, mean, std (per dimension) and count of a feature's frames (rows)."""
    values = np.asarray(values, dtype=float)
    values = values.reshape(len(values), -1)
    return {
        "min": values.min(axis=0).tolist(),
        "max": values.max(axis=0).tolist(),
        "mean": values.mean(axis=0).tolist(),
        "std": values.std(axis=0).tolist(),
        "count": [len(values)],
    }


def _stats(arrays: dict) -> dict:
    out = {}
    for name, array in arrays.items():
        values = np.asarray(array.flatten() if name in VECTORS else array, dtype=float)
        values = values.reshape(-1, len(VECTORS[name]) if name in VECTORS else 1)
        if len(values):
            out[name] = _feature_stats(values)
    return out


def _write_json(path: Path, body: dict) -> None:
    path.write_text(json.dumps(body, indent=2, allow_nan=False) + "\n")


def export_csv(store: Store, out: Path, user: str | None = None) -> Exported:
    """`episodes.csv` (one row per episode) and `frames.csv` (one per frame) under `out`."""
    demos, left_out = _demos(store, user)
    out.mkdir(parents=True, exist_ok=True)
    header = ["episode_index", "frame_index", "timestamp"] + [
        f"{feature}.{n}" for feature, names in VECTORS.items() for n in names
    ]
    frames = 0
    with (
        (out / "frames.csv").open("w", newline="") as f,
        (out / "episodes.csv").open("w", newline="") as g,
    ):
        rows, episodes = csv.writer(f), csv.writer(g)
        rows.writerow(header)
        episodes.writerow(
            [
                "episode_index",
                "user",
                "session",
                "episode",
                "demo_id",
                "task",
                "outcome",
                "arbitration",
                "ticks",
            ]
        )
        for episode_index, demo in enumerate(demos):
            vectors = frames_of(demo)
            stacked = np.hstack([vectors[name] for name in VECTORS])
            for t in range(demo["ticks"]):
                rows.writerow(
                    [episode_index, t, f"{vectors['timestamp'][t]:.6f}"]
                    + [f"{v:.9g}" for v in stacked[t]]
                )
            episodes.writerow(
                [
                    episode_index,
                    demo["user"],
                    demo["session"],
                    demo["episode"],
                    demo.get("demo_id") or "",
                    task_of(demo),
                    demo["outcome"],
                    demo["arbitration"],
                    demo["ticks"],
                ]
            )
            frames += demo["ticks"]
    return Exported(len(demos), frames, left_out)
