"""The robot's P policies by name (the wire's `policy`, protocols/messages.py POLICIES),
wired to the Panda: what the assist service and the in-process study build a session's P
from, so a new P is one entry here and one room in learners/."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from learners.assistance import PPolicy, StraightLineP
from learners.chomp import Plan
from learners.optimised import OptimisedP, PlanSource, solve
from learners.scene import Scene
from sim.panda import panda_model

# Where a policy that plans gets its plans: None, made inline (the simulated clock); or a
# maker of a PlanSource for the scene (the assist service's planner process, real clock).
PlanSourceMaker = Callable[[Scene], PlanSource] | None


def _straight(scene: Scene, planning: PlanSourceMaker = None) -> PPolicy:
    return StraightLineP(scene.goal_set())


def _optimised(scene: Scene, planning: PlanSourceMaker = None) -> PPolicy:
    plans = planning(scene) if planning is not None else None
    return OptimisedP(scene, panda_model(), plans=plans)


P_POLICIES: dict[str, Callable[[Scene, PlanSourceMaker], PPolicy]] = {
    "straight": _straight,
    "optimised": _optimised,
}


def p_policy(name: str, scene: Scene, planning: PlanSourceMaker = None) -> PPolicy:
    """The P policy `name` for a scene."""
    if name not in P_POLICIES:
        raise ValueError(f"unknown P policy {name!r}; choose one of {tuple(P_POLICIES)}")
    return P_POLICIES[name](scene, planning)


def plan_for_panda(
    scene: Scene, goal: int, joints: np.ndarray, previous: Plan | None
) -> Plan | None:
    """learners.optimised.solve for the Panda: what a planner process runs."""
    return solve(scene, panda_model(), goal, joints, previous)
