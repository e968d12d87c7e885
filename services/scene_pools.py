"""Legibility scenes and their query pools: built in a process of their own, and kept on
disk per scene seed.

A pool is every query's motion as the arm plays it (learners/legibility/playback.py): 10-20 s
of a core, most of it the arm's inverse kinematics sample by sample. Built on a thread of
the legibility service, that Python held the interpreter lock, and every other user's choice
waited for it: their next snippet took 300-650 ms instead of 30 (docs/performance.md). Built
by a child process (`python -m services.scene_pools SEED FILE`), it takes one core and none
of the service's lock; kept in a file, a restarted or second legibility service loads it in
milliseconds.

The files are a cache, not the lab's data: $ASSIST_POOLS, else $XDG_CACHE_HOME/assist/pools
(by default ~/.cache/assist/pools), shared by every store. Each is an .npz without pickles,
named by the scene seed and a digest of the code that makes pools (POOL_CODE), so a pool
made by other code is never loaded: it is built afresh. Deleting them costs a build each.
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import hashlib
import json
import logging
import os
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from learners.base.geometry import quat_to_matrix
from learners.base.scene import Scene
from learners.legibility.cue_bank import bank_features
from learners.legibility.observer import Layout, Snippet, layout_of
from learners.legibility.playback import JointMotion, end_rotation, hand_rotations, reach, track
from learners.legibility.queries import Query, build_pool
from learners.motion.limits import JointLimits, LimitError, playable_times
from learners.motion.sdf import geometry_field
from services.snippet_player import CONTROL_HZ as PLAY_HZ

log = logging.getLogger("assist.scene_pools")
ROOT = Path(__file__).resolve().parent.parent
# the code a pool is made by (packages, and this file): it names the pool's file
POOL_CODE = ("learners", "sim", "services/scene_pools.py")
BUILD_TIMEOUT_S = 600.0
POOLS_ENV = "ASSIST_POOLS"  # where the pools' files are kept (`cache_folder`)


@dataclass(frozen=True)
class ScenePool:
    """A legibility scene and its query pool as the arm plays it: each query's snippet is
    the hand motion the arm's joints give (learners/legibility/playback.py), and its cues are
    read from that, so the belief learns from what the user was shown."""

    scene: Scene
    layout: Layout
    pool: list[Query]
    start_joints: np.ndarray
    played: dict  # each motion's JointMotion, by id(query.snippet)

    def play(self, query: Query) -> JointMotion:
        """The query's motion as the arm plays it."""
        return self.played[id(query.snippet)]


@functools.cache
def robot():
    from sim.panda import panda_model

    return panda_model()


@functools.cache
def scene_setup(seed: int) -> tuple[Scene, Layout, list, np.ndarray]:
    """A legibility scene, its layout, its fields (one per goal, the goal left out) and the
    arm's start joints, made once per process."""
    from sim.panda import REST_POSTURE
    from sim.scenes import make_scene

    scene = make_scene(seed, "legibility")
    fields = [geometry_field(scene, leave_out=g) for g in range(len(scene.objects))]
    start = reach(
        robot(),
        REST_POSTURE,
        scene.start_position,
        quat_to_matrix(scene.start_orientation),
        iterations=300,
    )
    return scene, layout_of(scene), fields, start


def build(seed: int) -> ScenePool:
    """A legibility scene, its query pool played by the arm, and the arm's start joints
    (~10 s: the pool's paths, then each of its motions tracked)."""
    from learners.legibility.legible import pool_paths  # torch: loaded with the first pool
    from sim.panda import panda_limits

    scene, layout, fields, start = scene_setup(seed)
    limits = panda_limits()
    made: dict[int, JointMotion | None] = {}  # by id of the motion as made (stops share it)
    pool, played = [], {}
    for query in build_pool(layout, pool_paths(layout, fields)):
        key = id(query.snippet)
        if key not in made:
            made[key] = _playable(scene, start, query, fields[query.goal], limits)
            if made[key] is not None:
                played[id(made[key].snippet)] = made[key]
        if made[key] is None:
            continue
        shown = made[key].snippet
        features = bank_features(layout, shown)[query.stop_index]
        pool.append(dataclasses.replace(query, snippet=shown, features=features))
    refused = sum(motion is None for motion in made.values())
    if refused:
        log.warning(
            "scene %d: %d of %d motions cannot be played within the arm's limits; their "
            "queries are left out of the pool",
            seed,
            refused,
            len(made),
        )
    return ScenePool(scene, layout, pool, start, played)


def _playable(
    scene: Scene, start: np.ndarray, query: Query, field, limits: JointLimits
) -> JointMotion | None:
    """The query's motion tracked by the arm's joints (within the velocity limits between
    samples) and timed as the snippet player plays it, within the velocity, acceleration and
    jerk limits (learners/motion/limits.py `playable_times`); None where it cannot be."""
    rotations = hand_rotations(
        query.snippet, quat_to_matrix(scene.start_orientation), end_rotation(scene, query.goal)
    )
    motion = track(robot(), start, query.snippet, rotations, field, velocity=limits.velocity)
    try:
        times = playable_times(motion.snippet.times, motion.joints, limits, PLAY_HZ)
    except LimitError:
        return None
    return dataclasses.replace(motion, snippet=dataclasses.replace(motion.snippet, times=times))


# --- on disk -----------------------------------------------------------------------------

_QUERY_FIELDS = ("goal", "distractor", "path", "orientation", "aperture", "stop", "stop_index")
_SNIPPET_PARTS = ("times", "positions", "approach", "aperture")  # Snippet's, in its order
UNREADABLE = (OSError, ValueError, KeyError, TypeError)  # what reading a file not a pool raises


@functools.cache
def code_digest() -> str:
    """A digest of the code that makes pools: a pool file names the code that made it."""
    digest = hashlib.sha256()
    for part in POOL_CODE:
        sources = [ROOT / part] if part.endswith(".py") else sorted((ROOT / part).rglob("*.py"))
        for source in sources:
            digest.update(str(source.relative_to(ROOT)).encode())
            digest.update(source.read_bytes())
    return digest.hexdigest()[:16]


def cache_folder() -> Path:
    if os.environ.get(POOLS_ENV):
        return Path(os.environ[POOLS_ENV])
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "assist" / "pools"


def pool_file(folder: Path, seed: int) -> Path:
    return folder / f"scene-{seed}-{code_digest()}.npz"


def save(pool: ScenePool, path: Path) -> None:
    """Write the pool to `path` whole or not at all (a temporary file, then renamed)."""
    motions = list(pool.played.values())
    index = {id(m.snippet): k for k, m in enumerate(motions)}
    header = {
        "scene": pool.scene.to_dict(),
        "queries": [
            {**{f: getattr(q, f) for f in _QUERY_FIELDS}, "motion": index[id(q.snippet)]}
            for q in pool.pool
        ],
        "motions": [
            {"tracking_error": m.tracking_error, "clearance": m.clearance} for m in motions
        ],
    }
    arrays = {"header": np.frombuffer(json.dumps(header).encode(), dtype=np.uint8)}
    arrays["start_joints"] = pool.start_joints
    arrays["features"] = np.array([q.features for q in pool.pool])
    for k, m in enumerate(motions):
        arrays[f"joints{k}"] = m.joints
        for part in _SNIPPET_PARTS:
            arrays[f"{part}{k}"] = getattr(m.snippet, part)
    path.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.NamedTemporaryFile(dir=path.parent, suffix=".npz", delete=False) as out:
        try:
            np.savez(out, **arrays)
        except BaseException:
            os.unlink(out.name)
            raise
    os.replace(out.name, path)


def load(path: Path) -> ScenePool:
    """The pool `save` wrote; one of UNREADABLE where the file is not one."""
    with np.load(path, allow_pickle=False) as stored:
        header = json.loads(stored["header"].tobytes())
        motions = [
            JointMotion(
                stored[f"joints{k}"],
                Snippet(*(stored[f"{part}{k}"] for part in _SNIPPET_PARTS)),
                float(m["tracking_error"]),
                float(m["clearance"]),
            )
            for k, m in enumerate(header["motions"])
        ]
        features = stored["features"]
        start_joints = stored["start_joints"]
    scene = Scene.from_dict(header["scene"])
    pool = [
        Query(
            **{f: q[f] for f in _QUERY_FIELDS},
            snippet=motions[q["motion"]].snippet,
            features=features[k],
        )
        for k, q in enumerate(header["queries"])
    ]
    played = {id(m.snippet): m for m in motions}
    return ScenePool(scene, layout_of(scene), pool, start_joints, played)


def built_in_a_process(seed: int, folder: Path) -> ScenePool:
    """The scene's pool from its file in `folder`; where there is none (or it cannot be
    read), built by a child process into it first. RuntimeError if the build fails."""
    path = pool_file(folder, seed)
    try:
        return load(path)
    except FileNotFoundError:
        pass
    except UNREADABLE as exc:
        log.warning("scene seed=%d pool file unreadable, built again: %s", seed, exc)
    command = [sys.executable, "-m", "services.scene_pools", str(seed), str(path)]
    try:
        done = subprocess.run(
            command, cwd=ROOT, capture_output=True, text=True, timeout=BUILD_TIMEOUT_S
        )
    except subprocess.TimeoutExpired:
        raise RuntimeError(
            f"building scene {seed}'s pool took over {BUILD_TIMEOUT_S:.0f} s"
        ) from None
    if done.returncode != 0:
        last = (done.stderr.strip().splitlines() or ["(no output)"])[-1]
        raise RuntimeError(f"building scene {seed}'s pool failed (exit {done.returncode}): {last}")
    return load(path)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(
        prog="python -m services.scene_pools",
        description="Build a legibility scene's query pool into a file (as the legibility "
        "service does for a scene it has no file of).",
    )
    parser.add_argument("seed", type=int, help="the scene seed")
    parser.add_argument("file", type=Path, help="the .npz to write")
    options = parser.parse_args(argv)
    import torch

    from services.native import numpy_for_threads

    torch.set_num_threads(1)  # one core: the service's choices keep the other
    with numpy_for_threads():
        save(build(options.seed), options.file)


if __name__ == "__main__":
    main()
