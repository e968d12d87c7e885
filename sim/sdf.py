"""The signed distance field of a world as PyBullet holds it: its boxes read back from the
simulator, so the field is of what the simulator collides with (the trajectory benchmark
plans on it). learners/motion/sdf.py `geometry_field` builds the same field from the scene's own
geometry; a test holds the two together."""

from __future__ import annotations

import numpy as np

from learners.motion.sdf import BoxField
from sim.quiet import quiet_c_output

with quiet_c_output():
    import pybullet

_CACHE: dict[tuple, BoxField] = {}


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
    key = (world.scene.seed, world.scene.difficulty, include_objects)
    key = (*key, np.round(np.array(centers), 6).tobytes())
    if key not in _CACHE:
        _CACHE[key] = BoxField(np.array(centers), np.array(rotations), np.array(halves))
    return _CACHE[key]
