"""The robot's P policies by name (the wire's `policy`, protocols/messages.py POLICIES),
wired to the Panda: what the assist service and the in-process study build a session's P
from, so a new P is one entry here and one room in learners/.

The legible P is made for one user's observer model (learners/legibility/observer.py Theta); a user
with none gets the optimised P (`policy_in_use` says which a session has)."""

from __future__ import annotations

import functools
from collections.abc import Callable

import numpy as np

from learners.assist.assistance import PPolicy, StraightLineP
from learners.assist.legible_p import LegibleP, legible_motion
from learners.assist.optimised import OptimisedP, PlanSource, Solver, solve
from learners.base.scene import Scene
from learners.legibility.observer import Theta
from learners.motion.chomp import Plan
from sim.panda import panda_model

# Where a policy that plans gets its plans: None, made inline (the simulated clock); or a
# maker of a PlanSource running a solver for the scene (the assist service's planner
# process, real clock).
PlanSourceMaker = Callable[[Scene, Solver], PlanSource] | None


def plan_for_panda(
    scene: Scene, goal: int, joints: np.ndarray, previous: Plan | None
) -> Plan | None:
    """learners.assist.optimised.solve for the Panda: what a planner process runs."""
    return solve(scene, panda_model(), goal, joints, previous)


def _straight(scene: Scene, planning: PlanSourceMaker, observer: Theta | None) -> PPolicy:
    return StraightLineP(scene.goal_set())


def _optimised(scene: Scene, planning: PlanSourceMaker, observer: Theta | None) -> PPolicy:
    plans = planning(scene, plan_for_panda) if planning is not None else None
    return OptimisedP(scene, panda_model(), plans=plans)


def _legible(scene: Scene, planning: PlanSourceMaker, observer: Theta | None) -> PPolicy:
    if observer is None:
        return _optimised(scene, planning, observer)
    solver = functools.partial(legible_motion, observer)
    return LegibleP(scene, observer, motions=planning(scene, solver) if planning else None)


P_POLICIES: dict[str, Callable[[Scene, PlanSourceMaker, Theta | None], PPolicy]] = {
    "straight": _straight,
    "optimised": _optimised,
    "legible": _legible,
}


def policy_in_use(name: str, observer: Theta | None) -> str:
    """The P a session asking for `name` gets: the legible one needs an observer model."""
    return "optimised" if name == "legible" and observer is None else name


def p_policy(
    name: str, scene: Scene, planning: PlanSourceMaker = None, observer: Theta | None = None
) -> PPolicy:
    """The P policy `name` for a scene (and, for the legible P, the user's observer model)."""
    if name not in P_POLICIES:
        raise ValueError(f"unknown P policy {name!r}; choose one of {tuple(P_POLICIES)}")
    return P_POLICIES[name](scene, planning, observer)
