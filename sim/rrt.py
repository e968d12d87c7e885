"""The randomized baseline: OMPL's RRT-Connect with path simplification, on the same task
(start, and the goal set's grasp CHOMP would start toward) and the same collision checker as
the optimiser (the Panda's spheres against the scene's distance field, learners/motion/chomp.py).

Randomized by design, and seeded: two seeds give two paths for one task (the abstract's
fig. 5, which `assist bench trajopt` reproduces side by side with a seed per run), and one
seed gives one path, in any process.
"""

from __future__ import annotations

import numpy as np

from learners.motion.chomp import Chomp, GraspSet


def _ompl(seed: int):
    """OMPL's modules, its generator reseeded: every RNG a planner, sampler and simplifier
    made after this draws from `seed` (OMPL says reseeding after the first RNG breaks
    determinism; that holds for RNGs made before, and a run makes all of its own anew)."""
    from ompl import base, geometric, util

    util.setLogLevel(util.LOG_NONE)  # silence its note on reseeding
    util.RNG.setSeed(max(1, seed))  # 0 is not a seed to OMPL
    util.setLogLevel(util.LOG_ERROR)
    return base, geometric


def clear(chomp: Chomp, q: np.ndarray) -> bool:
    """The optimiser's own test: every sphere `margin` clear of the scene, and the robot's
    spheres within the self tolerance of each other."""
    robot, s = chomp.robot, chomp.settings
    points, _ = robot.chain.points(q[None], robot.sphere_links, robot.sphere_centers, False)
    d, _ = chomp.field.distance(points[0])
    if float((d - robot.sphere_radii).min()) < s.margin:
        return False
    if len(robot.self_pairs):
        a, b = robot.self_pairs.T
        gap = np.linalg.norm(points[0, a] - points[0, b], axis=-1)
        if float((gap - robot.sphere_radii[a] - robot.sphere_radii[b]).min()) < -s.self_tolerance:
            return False
    return True


def rrt_connect(
    chomp: Chomp,
    start: np.ndarray,
    goals: GraspSet,
    waypoints: int,
    seed: int,
    time_limit: float = 2.0,
) -> np.ndarray | None:
    """A simplified RRT-Connect path from start to the IK solution CHOMP would head for,
    as `waypoints + 1` states evenly spaced along it; None if none was found in time."""
    base, geometric = _ompl(seed)
    initial, _ = chomp.initial(start, goals)
    goal = initial[-1]
    chain = chomp.robot.chain
    space = base.RealVectorStateSpace(chain.dof)
    bounds = base.RealVectorBounds(chain.dof)
    for i in range(chain.dof):
        bounds.setLow(i, float(chain.lower[i]))
        bounds.setHigh(i, float(chain.upper[i]))
    space.setBounds(bounds)
    setup = geometric.SimpleSetup(space)
    setup.setStateValidityChecker(
        lambda state: clear(chomp, np.array([state[i] for i in range(chain.dof)]))
    )
    setup.getSpaceInformation().setStateValidityCheckingResolution(0.005)
    begin, end = space.allocState(), space.allocState()
    for i in range(chain.dof):
        begin[i], end[i] = float(start[i]), float(goal[i])
    setup.setStartAndGoalStates(begin, end)
    setup.setPlanner(geometric.RRTConnect(setup.getSpaceInformation()))
    if not setup.solve(time_limit) or not setup.haveExactSolutionPath():
        return None
    setup.simplifySolution()
    path = setup.getSolutionPath()
    path.interpolate(waypoints + 1)
    return np.array(
        [[path.getState(k)[i] for i in range(chain.dof)] for k in range(path.getStateCount())]
    )
