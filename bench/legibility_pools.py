"""The legibility benches' scenes and query pools, each made once per process (a scene's pool
paths are optimised motions: seconds each)."""

from __future__ import annotations

import functools

from learners.legibility.legible import pool_paths
from learners.legibility.observer import Layout, layout_of
from learners.motion.sdf import geometry_field


@functools.cache
def scene_of(seed: int):
    """A legibility scene as the world keeps it, and the arm's start joints there."""
    from sim.world import open_world

    world = open_world(seed, "legibility", 3)
    try:
        return world.scene, world.start_joints.copy()
    finally:
        world.close()


@functools.cache
def pools_of(seed: int) -> tuple[Layout, list, dict]:
    """A scene's layout, fields (one per goal, the goal left out) and pool paths."""
    scene, _ = scene_of(seed)
    layout = layout_of(scene)
    fields = [geometry_field(scene, leave_out=g) for g in range(len(scene.objects))]
    paths = pool_paths(layout, fields)
    return layout, fields, paths
