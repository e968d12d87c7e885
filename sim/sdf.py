"""The signed distance field of a scene: its boxes (the table, the objects, the walls).

Two builders of the same field. `scene_field` reads the boxes back from PyBullet, so the
field is of what the simulator collides with (the trajectory benchmark plans on it).
`geometry_field` builds it from the scene's own geometry, for a service that knows the
scene only from its message and has no simulator (the assist service's P); a test holds
the two together. Both are cached per scene."""

from __future__ import annotations

import numpy as np
import pybullet

from learners.sdf import BoxField
from sim.scenes import TABLE, Box, Scene

_CACHE: dict[tuple, BoxField] = {}


def _cached(key: tuple, centers, rotations, halves) -> BoxField:
    key = (*key, np.round(np.array(centers), 6).tobytes())
    if key not in _CACHE:
        _CACHE[key] = BoxField(np.array(centers), np.array(rotations), np.array(halves))
    return _CACHE[key]


def scene_field(world, include_objects: bool = True) -> BoxField:
    """The field of a sim.world.World's scene. `include_objects` False leaves out the
    objects (the goals the hand must reach into) and keeps the table, the walls and the
    objects no grasp reaches."""
    b = world.bullet
    bodies = [world.table, *world.obstacle_ids, *world.unreachable_ids]
    if include_objects:
        bodies += world.object_ids
    centers, rotations, halves = [], [], []
    for body in bodies:
        position, orientation = b.getBasePositionAndOrientation(body)
        for shape in b.getCollisionShapeData(body, -1):
            if shape[2] != pybullet.GEOM_BOX:
                raise ValueError(f"body {body} has a shape of type {shape[2]}, not a box")
            rotation = np.array(b.getMatrixFromQuaternion(orientation)).reshape(3, 3)
            centers.append(np.asarray(position) + rotation @ np.asarray(shape[5]))
            rotations.append(rotation)
            halves.append(0.5 * np.asarray(shape[3]))
    key = ("bullet", world.scene.seed, world.scene.difficulty, include_objects)
    return _cached(key, centers, rotations, halves)


def _yaw_matrix(box: Box) -> np.ndarray:
    c, s = np.cos(box.yaw), np.sin(box.yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def geometry_field(scene: Scene, leave_out: int | None = None) -> BoxField:
    """The field of the table, the obstacles and every object of `scene` but `leave_out`
    (an index into scene.objects: the goal, which the hand must reach into)."""
    boxes = [TABLE, *scene.obstacles, *scene.unreachable]
    boxes += [o.box for k, o in enumerate(scene.objects) if k != leave_out]
    key = ("geometry", scene.seed, scene.difficulty, leave_out)
    return _cached(
        key,
        [b.center for b in boxes],
        [_yaw_matrix(b) for b in boxes],
        [b.half_extents for b in boxes],
    )
