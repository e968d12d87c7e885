"""Tabletop scenes drawn from a seed: objects, their grasp sets, obstacles and the start pose.

Pure geometry (no PyBullet), so scenes can be made, checked and compared anywhere; the data
types are learners/base/scene.py's. The world (`sim.world`) then builds a scene in PyBullet and
drops grasps the arm cannot reach without collision.

Two difficulties, for the study of assistance:
    easy  3-6 objects far apart (>= 18 cm), top grasps, no obstacle.
    hard  4-7 tall, elongated objects close together (>= 13 cm), side grasps and top grasps
          across the narrow side only (either way the hand must be turned to fit), and a
          wall between the start and the objects.
and one more kind, for learning how a user moves:
    wall  3-5 objects as in easy (>= 15 cm apart), behind a wall taller than the start,
          so that the straight way to most of them is blocked and people choose: over the
          wall, around its ends, or one axis at a time (`assist bench learning`).
and one for learning how a user reads the robot's motion:
    legibility  3-5 objects in a row across the robot's front, 12-15 cm apart (so at least
          one goal lies between two others, where the path alone cannot be made legible),
          each with one narrow side of its own width (2.4-6 cm) to grasp from above, so
          the gripper's opening can tell them apart; no obstacle (`assist bench legibility`).
"""

from __future__ import annotations

import numpy as np

from learners.base.geometry import hand_orientation
from learners.base.goals import Grasp
from learners.base.scene import Box, Scene, SceneObject
from protocols.messages import SCENE_KINDS

STUDY_DIFFICULTIES = ("easy", "hard")  # the study's tasks; SCENE_KINDS adds wall
# how many objects a scene of each kind holds, fewest and most: no scene of a kind can
# offer more goals than its most
OBJECT_COUNTS = {"easy": (3, 6), "hard": (4, 7), "wall": (3, 5), "legibility": (3, 5)}
MAX_GRIPPER_SPAN = 0.065
TOP_GRASP_DEPTH = 0.025
MIN_GRASP_HEIGHT = 0.045
SIDE_GRASP_BELOW_TOP = 0.035
SIDE_GRASP_INSET = 0.02


PALETTE = (
    (0.85, 0.33, 0.10, 1.0),
    (0.00, 0.45, 0.74, 1.0),
    (0.47, 0.67, 0.19, 1.0),
    (0.93, 0.69, 0.13, 1.0),
    (0.49, 0.18, 0.56, 1.0),
    (0.30, 0.75, 0.93, 1.0),
    (0.64, 0.08, 0.18, 1.0),
    (0.20, 0.20, 0.20, 1.0),
)


def top_grasps(box: Box) -> tuple[Grasp, ...]:
    """Grasps from above, fingers closing across each side narrow enough to fit."""
    u, v = box.axes()
    down = np.array([0.0, 0.0, -1.0])
    depth = min(TOP_GRASP_DEPTH, box.half_extents[2])
    position = box.center + np.array([0.0, 0.0, box.half_extents[2] - depth])
    grasps = []
    for closing, span in ((u, 2 * box.half_extents[0]), (v, 2 * box.half_extents[1])):
        if span <= MAX_GRIPPER_SPAN:
            for sign in (1.0, -1.0):
                grasps.append(Grasp(position.copy(), hand_orientation(down, sign * closing), down))
    return tuple(grasps)


def side_grasps(box: Box) -> tuple[Grasp, ...]:
    """Horizontal grasps near the top, approaching each face the robot can come at."""
    u, v = box.axes()
    radial = box.center.copy()
    radial[2] = 0.0
    radial /= np.linalg.norm(radial)
    height = max(MIN_GRASP_HEIGHT, 2 * box.half_extents[2] - SIDE_GRASP_BELOW_TOP)
    hx, hy = box.half_extents[:2]
    grasps = []
    for approach, closing, span, depth in (
        (u, v, 2 * hy, hx),
        (-u, v, 2 * hy, hx),
        (v, u, 2 * hx, hy),
        (-v, u, 2 * hx, hy),
    ):
        if span > MAX_GRIPPER_SPAN or float(approach @ radial) < -0.2:
            continue
        # The fingertips reach SIDE_GRASP_INSET past the near face, so the palm stays clear.
        near = box.center[:2] - approach[:2] * max(0.0, depth - SIDE_GRASP_INSET)
        position = np.array([near[0], near[1], height])
        for sign in (1.0, -1.0):
            grasps.append(
                Grasp(position.copy(), hand_orientation(approach, sign * closing), approach)
            )
    return tuple(grasps)


def _place(rng: np.random.Generator, n: int, x_range, y_range, separation: float) -> np.ndarray:
    points: list[np.ndarray] = []
    for _ in range(10_000):
        candidate = np.array([rng.uniform(*x_range), rng.uniform(*y_range)])
        if all(np.linalg.norm(candidate - p) >= separation for p in points):
            points.append(candidate)
            if len(points) == n:
                return np.array(points)
    raise RuntimeError(f"could not place {n} objects {separation} m apart")


def _easy_objects(rng: np.random.Generator, xy: np.ndarray) -> tuple[SceneObject, ...]:
    objects = []
    for i, (x, y) in enumerate(xy):
        half = np.array([rng.uniform(0.015, 0.03), rng.uniform(0.015, 0.03), 0.0])
        half[2] = rng.uniform(0.04, 0.08)
        box = Box(
            f"object{i}",
            np.array([x, y, half[2]]),
            half,
            float(rng.uniform(0.0, np.pi / 2)),
            PALETTE[i % len(PALETTE)],
        )
        objects.append(SceneObject(box, top_grasps(box)))
    return tuple(objects)


def _hard_objects(rng: np.random.Generator, xy: np.ndarray) -> list[SceneObject]:
    objects = []
    for i, (x, y) in enumerate(xy):
        half = np.array([rng.uniform(0.045, 0.07), rng.uniform(0.015, 0.03), 0.0])
        half[2] = rng.uniform(0.09, 0.12)
        box = Box(
            f"object{i}",
            np.array([x, y, half[2]]),
            half,
            float(np.arctan2(y, x) + rng.uniform(-0.4, 0.4)),
            PALETTE[i % len(PALETTE)],
        )
        objects.append(SceneObject(box, side_grasps(box) + top_grasps(box)))
    return objects


def _object_count(difficulty: str, rng: np.random.Generator, n_objects: int | None) -> int:
    fewest, most = OBJECT_COUNTS[difficulty]
    n = int(rng.integers(fewest, most + 1)) if n_objects is None else n_objects
    if not 3 <= n <= 8:
        raise ValueError(f"a scene has 3-8 objects, asked for {n}")
    return n


def _wall_scene(seed: int, rng: np.random.Generator, n_objects: int | None) -> Scene:
    n = _object_count("wall", rng, n_objects)
    xy = _place(rng, n, (0.50, 0.72), (-0.30, 0.30), 0.15)
    half = np.array([0.02, rng.uniform(0.12, 0.16), rng.uniform(0.16, 0.18)])
    center = np.array([rng.uniform(0.40, 0.42), rng.uniform(-0.03, 0.03), half[2]])
    wall = Box("wall", center, half, 0.0, (0.5, 0.5, 0.55, 1.0))
    start = np.array([0.28, 0.0, 0.30])
    return Scene(seed, "wall", _easy_objects(rng, xy), (wall,), start)


def _legibility_scene(seed: int, rng: np.random.Generator, n_objects: int | None) -> Scene:
    n = _object_count("legibility", rng, n_objects)
    gaps = rng.uniform(0.12, 0.15, size=n - 1)
    y = np.concatenate([[0.0], np.cumsum(gaps)])
    y -= y.mean()
    x = 0.58 + rng.uniform(-0.03, 0.03, size=n)
    widths = rng.permutation(np.linspace(0.024, 0.06, n)) + rng.uniform(-0.003, 0.003, size=n)
    objects = []
    for i in range(n):
        half = np.array([widths[i] / 2, 0.04, rng.uniform(0.04, 0.07)])  # 8 cm: no grasp
        box = Box(f"object{i}", np.array([x[i], y[i], half[2]]), half, 0.0, PALETTE[i])
        objects.append(SceneObject(box, top_grasps(box)))
    return Scene(seed, "legibility", tuple(objects), (), np.array([0.30, 0.0, 0.38]))


def make_scene(seed: int, difficulty: str, n_objects: int | None = None) -> Scene:
    """A new tabletop for a session; the same seed and difficulty give the same scene."""
    if difficulty not in SCENE_KINDS:
        raise ValueError(f"unknown difficulty {difficulty!r}; choose one of {SCENE_KINDS}")
    rng = np.random.default_rng([seed, SCENE_KINDS.index(difficulty)])
    if difficulty == "wall":
        return _wall_scene(seed, rng, n_objects)
    if difficulty == "legibility":
        return _legibility_scene(seed, rng, n_objects)
    easy = difficulty == "easy"
    n = _object_count(difficulty, rng, n_objects)
    if easy:
        xy = _place(rng, n, (0.40, 0.70), (-0.32, 0.32), 0.18)
    else:
        xy = _place(rng, n, (0.48, 0.70), (-0.30, 0.30), 0.13)
    objects = list(_easy_objects(rng, xy)) if easy else _hard_objects(rng, xy)
    obstacles: tuple[Box, ...] = ()
    if not easy:
        half = np.array([0.02, rng.uniform(0.08, 0.12), rng.uniform(0.05, 0.07)])
        center = np.array([rng.uniform(0.36, 0.39), rng.uniform(-0.05, 0.05), half[2]])
        obstacles = (Box("wall", center, half, 0.0, (0.5, 0.5, 0.55, 1.0)),)
    start = np.array([0.30, 0.0, 0.42]) if easy else np.array([0.28, 0.0, 0.22])
    return Scene(seed, difficulty, tuple(objects), obstacles, start)
