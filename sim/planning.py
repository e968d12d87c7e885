"""The trajectory optimiser wired to a PyBullet world: the Panda's model, the scene's field
(without the goal object, which the hand must reach into), and a goal's grasps as a goal set.
"""

from __future__ import annotations

import functools

import numpy as np

from learners.chomp import Chomp, ChompSettings, GoalSet, RobotModel
from learners.sdf import BoxField
from sim.panda import GRASP_LINK, panda_chain, panda_spheres
from sim.world import REST_POSTURE, World

NEIGHBOURS = 3  # spheres on links this close in the chain may touch


@functools.cache
def panda_model() -> RobotModel:
    """The Panda's chain and spheres, and the sphere pairs that must keep apart: on links
    more than NEIGHBOURS apart and clear of each other in the rest posture (the spheres are
    generous, so some pairs of a folded wrist always overlap; those are left out)."""
    chain = panda_chain()
    spheres = panda_spheres()
    points, _ = chain.points(REST_POSTURE[None], spheres.links, spheres.centers, jacobians=False)
    pairs = []
    for a in range(len(spheres)):
        for b in range(a + 1, len(spheres)):
            if abs(int(spheres.links[a]) - int(spheres.links[b])) <= NEIGHBOURS:
                continue
            gap = np.linalg.norm(points[0, a] - points[0, b]) - spheres.radii[a] - spheres.radii[b]
            if gap > 0:
                pairs.append((a, b))
    return RobotModel(
        chain,
        spheres.links,
        spheres.centers,
        spheres.radii,
        np.array(pairs, dtype=int).reshape(-1, 2),
        chain.link(GRASP_LINK),
    )


def scene_boxes(world: World, leave_out: int | None = None) -> BoxField:
    """The field of the table, the walls and every object but `leave_out` (an index into
    world.scene.objects)."""
    from sim.sdf import scene_field

    full = scene_field(world)
    if leave_out is None:
        return full
    center = world.scene.objects[leave_out].box.center
    keep = np.linalg.norm(full.centers - center, axis=1) > 1e-6
    return BoxField(full.centers[keep], full.rotations[keep], full.half_extents[keep])


def goal_set(world: World, goal: int) -> GoalSet:
    grasps = world.scene.objects[goal].grasps
    return GoalSet(
        np.array([g.position for g in grasps]), np.array([g.orientation for g in grasps])
    )


def planner(world: World, goal: int, settings: ChompSettings | None = None) -> Chomp:
    """CHOMP for reaching `goal` in this world (its object left out of the field)."""
    return Chomp(panda_model(), scene_boxes(world, leave_out=goal), settings or ChompSettings())
