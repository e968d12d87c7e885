"""`assist bench trajopt`: the optimiser (CHOMP with goal sets, learners/motion/chomp.py) against
OMPL's RRT-Connect with simplification (sim/rrt.py), on the same tasks and collision checker.

Tasks: wall scenes (a wall taller than the start between it and 3-5 objects), one goal each,
from the world's start posture. Per task: a cold plan, a warm replan once the hand has moved
5 cm along the plan, and an RRT-Connect path. Figures: success (clear by the margin, ending
within 1 cm and 5 degrees of a grasp of the goal), plan and replan times, the cost
(smoothness + length in joint space, both paths as 51 states evenly spaced in time) of the
optimiser over RRT's, and on one task run 20 times: the largest deviation between the
optimiser's runs against the mean pairwise deviation of RRT's (the abstract's fig. 5).
Each cold plan is then time-parameterised within the arm's velocity, acceleration and jerk
limits (learners/motion/limits.py `time_parameterise`, sampled at TIMED_HZ) and checked
(`check_motion`, which stops the bench naming the joint where a plan passes a limit):
`timed_s_p50` is how long the arm takes to play one.
"""

from __future__ import annotations

import argparse
import itertools
import time

import numpy as np

from bench.common import percentiles
from cli.args import integer
from cli.progress import progress_bar
from learners.assist.optimised import grasp_set
from learners.motion.chomp import Chomp
from learners.motion.limits import check_motion, time_parameterise
from sim.panda import GRASP_LINK_NAME, panda_limits
from sim.planning import planner
from sim.rrt import rrt_connect
from sim.world import open_world

HAND_MOVE = 0.05
TIMED_HZ = 100.0  # the control rate a played plan is sampled at


def path_cost(path: np.ndarray) -> float:
    """Smoothness n/2 sum |dq|^2 plus length sum |dq| of a path of n + 1 states."""
    steps = np.diff(path, axis=0)
    return 0.5 * len(steps) * float(np.sum(steps**2)) + float(np.sum(np.linalg.norm(steps, axis=1)))


def deviation(a: np.ndarray, b: np.ndarray) -> float:
    """Mean joint-space distance (rad) between two paths at equal times."""
    return float(np.mean(np.linalg.norm(a - b, axis=1)))


def hand_path(chomp: Chomp, path: np.ndarray) -> np.ndarray:
    chain = chomp.robot.chain
    frames, _, _ = chain.frames(path)
    return frames[:, chain.link(GRASP_LINK_NAME), :3, 3]


def _moved_start(chomp: Chomp, plan) -> np.ndarray:
    """The first waypoint of the plan at which the hand is HAND_MOVE from where it began."""
    hand = hand_path(chomp, plan.trajectory)
    far = np.flatnonzero(np.linalg.norm(hand - hand[0], axis=1) >= HAND_MOVE)
    return plan.trajectory[far[0] if len(far) else len(hand) // 2]


def _blocked_task(seed: int, scenes: int):
    """The first task of the benchmark whose straight joint-space line hits something: the
    repeated task, so that both planners have a way round to find (where the straight line
    is clear, RRT-Connect returns it every time, and repeatability says nothing)."""
    for k in range(scenes):
        world = open_world(seed * 100_003 + k, "wall")
        goal = k % len(world.scene.objects)
        chomp = planner(world, goal)
        if not chomp.straight_line_clear(world.start_joints, grasp_set(world.scene, goal)):
            return world, goal
        world.close()
    return open_world(seed * 100_003, "wall"), 0


def _task(seed: int, k: int) -> dict:
    """One task: a cold plan, a warm replan from 5 cm along it, RRT-Connect."""
    world = open_world(seed * 100_003 + k, "wall")
    try:
        goal = k % len(world.scene.objects)
        chomp = planner(world, goal)
        goals = grasp_set(world.scene, goal)
        start = world.start_joints
        blocked = not chomp.straight_line_clear(start, goals)
        began = time.perf_counter()
        plan = chomp.plan(start, goals)
        plan_ms = (time.perf_counter() - began) * 1e3
        moved = _moved_start(chomp, plan)
        began = time.perf_counter()
        again = chomp.replan(moved, goals, plan)
        replan_ms = (time.perf_counter() - began) * 1e3
        began = time.perf_counter()
        rrt = rrt_connect(chomp, start, goals, chomp.settings.waypoints, seed=seed * 100_003 + k)
        rrt_ms = (time.perf_counter() - began) * 1e3
    finally:
        world.close()
    times, joints = time_parameterise(plan.trajectory, panda_limits(), TIMED_HZ)
    check_motion(times, joints, panda_limits(), f"task {k}'s plan, timed")
    return {
        "ok": plan.ok(chomp.settings),
        "timed_s": float(times[-1]),
        "replan_ok": again.ok(chomp.settings),
        "plan_ms": plan_ms,
        "replan_ms": replan_ms,
        "rrt_ok": rrt is not None,
        "rrt_ms": rrt_ms,
        "cost_ratio": path_cost(plan.trajectory) / path_cost(rrt) if rrt is not None else None,
        "clearance": plan.clearance,
        "blocked": blocked,
        "waypoints": chomp.settings.waypoints,
    }


def _repeated(seed: int, scenes: int, repeats: int) -> dict:
    """The blocked task planned `repeats` times by each planner: their joint paths, and
    the hand's paths for the plot."""
    world, goal = _blocked_task(seed, scenes)
    try:
        chomp, goals = planner(world, goal), grasp_set(world.scene, goal)
        ours = [chomp.plan(world.start_joints, goals).trajectory for _ in range(repeats)]
        theirs = [  # a seed a run: the spread is the planner's, and the figures repeat
            rrt_connect(chomp, world.start_joints, goals, chomp.settings.waypoints, seed=r + 1)
            for r in range(repeats)
        ]
        theirs = [p for p in theirs if p is not None]
        return {
            "ours": ours,
            "theirs": theirs,
            "chomp": [hand_path(chomp, p) for p in ours],
            "rrt": [hand_path(chomp, p) for p in theirs],
            "wall": world.scene.obstacles[0],
            "goal": world.scene.objects[goal].box.center,
        }
    finally:
        world.close()


def run(scenes: int = 50, repeats: int = 20, seed: int = 0, progress=None) -> tuple[dict, dict]:
    """The figures, and the hand paths of the repeated task (for the plot)."""
    rows = []
    for k in range(scenes):
        rows.append(_task(seed, k))
        if progress is not None:
            progress.update(1)
    paths = _repeated(seed, scenes, repeats)
    ours, theirs = paths.pop("ours"), paths.pop("theirs")
    ratios = [r["cost_ratio"] for r in rows if r["cost_ratio"] is not None]
    figures = {
        "scenes": scenes,
        "waypoints": rows[0]["waypoints"],
        "success_rate": float(np.mean([r["ok"] for r in rows])),
        "replan_success_rate": float(np.mean([r["replan_ok"] for r in rows])),
        "plan_ms_p50": percentiles([r["plan_ms"] for r in rows], 50)[0],
        "plan_ms_p99": percentiles([r["plan_ms"] for r in rows], 99)[0],
        "replan_ms_p50": percentiles([r["replan_ms"] for r in rows], 50)[0],
        "timed_s_p50": percentiles([r["timed_s"] for r in rows], 50)[0],
        "rrt_success_rate": float(np.mean([r["rrt_ok"] for r in rows])),
        "rrt_ms_p50": percentiles([r["rrt_ms"] for r in rows], 50)[0],
        "cost_ratio_vs_rrt": float(np.median(ratios)) if ratios else None,
        "repeats": repeats,
        "repeat_max_dev_rad": max(deviation(p, ours[0]) for p in ours),
        "rrt_mean_pairwise_dev_rad": float(
            np.mean([deviation(a, b) for a, b in itertools.combinations(theirs, 2)])
        )
        if len(theirs) > 1
        else None,
        "min_clearance_m": float(min(r["clearance"] for r in rows)),
        "straight_line_blocked": float(np.mean([r["blocked"] for r in rows])),
    }
    return figures, paths


def plot(paths: dict, path: str) -> None:
    """The hand's path of every run of one task, both planners (the abstract's fig. 5)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Rectangle

    fig, axes = plt.subplots(1, 2, figsize=(10, 4.2), sharex=True, sharey=True)
    wall = paths["wall"]
    for ax, name, title in (
        (axes[0], "rrt", "RRT-Connect + simplification"),
        (axes[1], "chomp", "CHOMP (goal set)"),
    ):
        for hand in paths[name]:
            ax.plot(hand[:, 0], hand[:, 2], lw=1, alpha=0.7)
        corner = (wall.center[0] - wall.half_extents[0], 0.0)
        ax.add_patch(
            Rectangle(corner, 2 * wall.half_extents[0], 2 * wall.half_extents[2], color="0.6")
        )
        ax.plot(paths["goal"][0], paths["goal"][2], "k*", ms=12)
        ax.set_title(f"{title}: {len(paths[name])} runs")
        ax.set_xlabel("x (m)")
        ax.set_aspect("equal")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("z (m)")
    fig.suptitle("The hand's path, one task planned again and again (side view)")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--scenes", type=integer(1), default=50, help="tasks, one per scene (50)")
    parser.add_argument(
        "--repeats", type=integer(2), default=20, help="runs of the repeated task (20)"
    )
    parser.add_argument(
        "--plot", default="trajopt.png", help="PNG of the hand's paths (trajopt.png); '' for none"
    )


def main(options: argparse.Namespace) -> dict:
    with progress_bar(options.scenes, options.json, "scene", "trajopt") as bar:
        figures, paths = run(scenes=options.scenes, repeats=options.repeats, progress=bar)
    if options.plot:
        plot(paths, options.plot)
        figures["plot"] = options.plot
    return figures
