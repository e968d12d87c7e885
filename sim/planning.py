"""CHOMP on a PyBullet world: the field of its boxes as the simulator holds them, a goal's
object left out (`assist bench trajopt` and the tests plan on this; the robot's P plans on
the scene's own geometry instead, learners/assist/optimised.py)."""

from __future__ import annotations

import numpy as np

from learners.motion.chomp import Chomp, ChompSettings
from learners.motion.sdf import BoxField
from sim.panda import panda_model
from sim.sdf import scene_field


def scene_boxes(world, leave_out: int | None = None) -> BoxField:
    """The field of the table, the walls and every object but `leave_out` (an index into
    world.scene.objects), as PyBullet holds them."""
    full = scene_field(world)
    if leave_out is None:
        return full
    center = world.scene.objects[leave_out].box.center
    keep = np.linalg.norm(full.centers - center, axis=1) > 1e-6
    return BoxField(full.centers[keep], full.rotations[keep], full.half_extents[keep])


def planner(world, goal: int, settings: ChompSettings | None = None) -> Chomp:
    """CHOMP for reaching `goal` in this world (its object left out of the field)."""
    return Chomp(panda_model(), scene_boxes(world, leave_out=goal), settings or ChompSettings())
