"""A tabletop scene as data: its boxes, its objects with their grasp sets, its obstacles and
the hand's start pose. Pure (no simulator), so the services, the learners and any client
can hold a scene; sim/scenes.py draws new ones and sim/world.py builds them in PyBullet.

Coordinates: the table top is z = 0, the Panda's base is at the origin, objects lie in front
of it (+x). `Scene.to_dict()` / `Scene.from_dict()` give the `scene` body of the wire
(protocols/messages.py SCENE).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from learners.base.geometry import hand_orientation
from learners.base.goals import Goal, GoalSet, Grasp

START_ORIENTATION = hand_orientation(np.array([0.0, 0.0, -1.0]), np.array([0.0, -1.0, 0.0]))


@dataclass(frozen=True)
class Box:
    """An oriented box resting on the table (yaw only)."""

    name: str
    center: np.ndarray
    half_extents: np.ndarray
    yaw: float = 0.0
    color: tuple[float, float, float, float] = (0.6, 0.6, 0.6, 1.0)

    def axes(self) -> tuple[np.ndarray, np.ndarray]:
        c, s = np.cos(self.yaw), np.sin(self.yaw)
        return np.array([c, s, 0.0]), np.array([-s, c, 0.0])

    def rotation(self) -> np.ndarray:
        """The box's frame in the world's: a turn of `yaw` about z."""
        c, s = np.cos(self.yaw), np.sin(self.yaw)
        return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])

    def to_dict(self) -> dict:
        return {
            "name": self.name,
            "center": np.asarray(self.center).tolist(),
            "half_extents": np.asarray(self.half_extents).tolist(),
            "yaw": float(self.yaw),
            "color": [float(c) for c in self.color],
        }

    @classmethod
    def from_dict(cls, body: dict) -> Box:
        return cls(
            body["name"],
            np.array(body["center"]),
            np.array(body["half_extents"]),
            float(body["yaw"]),
            tuple(body["color"]),
        )


TABLE = Box(  # every scene's table: its top is z = 0
    "table", np.array([0.45, 0.0, -0.02]), np.array([0.65, 0.8, 0.02]), color=(0.8, 0.7, 0.55, 1.0)
)


def _grasp_dict(grasp: Grasp) -> dict:
    return {
        "position": np.asarray(grasp.position).tolist(),
        "orientation": np.asarray(grasp.orientation).tolist(),
        "approach": np.asarray(grasp.approach).tolist(),
    }


def _grasp_of(body: dict) -> Grasp:
    return Grasp(
        np.array(body["position"]), np.array(body["orientation"]), np.array(body["approach"])
    )


@dataclass(frozen=True)
class SceneObject:
    box: Box
    grasps: tuple[Grasp, ...]

    @property
    def name(self) -> str:
        return self.box.name


@dataclass(frozen=True)
class Scene:
    seed: int
    difficulty: str
    objects: tuple[SceneObject, ...]
    obstacles: tuple[Box, ...]
    start_position: np.ndarray
    start_orientation: np.ndarray = field(default_factory=lambda: START_ORIENTATION.copy())
    # objects no grasp of the arm reaches: not goals, but still boxes on the table
    unreachable: tuple[Box, ...] = ()

    def goal_set(self) -> GoalSet:
        return GoalSet([Goal(o.name, o.grasps) for o in self.objects])

    def with_objects(self, objects: tuple[SceneObject, ...]) -> Scene:
        """The scene with only `objects` as goals; the others become unreachable boxes."""
        kept = {o.name for o in objects}
        dropped = tuple(o.box for o in self.objects if o.name not in kept)
        return Scene(
            self.seed,
            self.difficulty,
            objects,
            self.obstacles,
            self.start_position,
            self.start_orientation,
            self.unreachable + dropped,
        )

    def boxes(self, leave_out: int | None = None) -> list[Box]:
        """Everything solid: the table, the obstacles, the unreachable objects and every
        object but `leave_out` (an index into `objects`)."""
        boxes = [TABLE, *self.obstacles, *self.unreachable]
        return boxes + [o.box for k, o in enumerate(self.objects) if k != leave_out]

    def to_dict(self) -> dict:
        """The wire's `scene` body."""
        return {
            "seed": int(self.seed),
            "difficulty": self.difficulty,
            "objects": [
                {"box": o.box.to_dict(), "grasps": [_grasp_dict(g) for g in o.grasps]}
                for o in self.objects
            ],
            "obstacles": [b.to_dict() for b in self.obstacles],
            "unreachable": [b.to_dict() for b in self.unreachable],
            "start_position": np.asarray(self.start_position).tolist(),
            "start_orientation": np.asarray(self.start_orientation).tolist(),
        }

    @classmethod
    def from_dict(cls, body: dict) -> Scene:
        """The scene a validated `scene` body describes (objects keep only their listed grasps)."""
        objects = tuple(
            SceneObject(Box.from_dict(o["box"]), tuple(_grasp_of(g) for g in o["grasps"]))
            for o in body["objects"]
        )
        return cls(
            int(body["seed"]),
            body["difficulty"],
            objects,
            tuple(Box.from_dict(b) for b in body["obstacles"]),
            np.array(body["start_position"]),
            np.array(body["start_orientation"]),
            tuple(Box.from_dict(b) for b in body.get("unreachable", [])),
        )
