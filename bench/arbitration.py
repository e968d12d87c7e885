"""`assist bench arbitration`: arbitrating while the robot learns, the fixed modes against
adaptive (learners/assist/adaptive.py), with the same users and seeds.

The fixed modes are timid and aggressive and their yielding twins (`timid:yield`,
`aggressive:yield`: learners/assist/arbitration.py), which give way while the user pushes against P
by the same rule adaptive's members do. Without the twins a difference between adaptive and
aggressive would mix two things: choosing the member per episode, and yielding within it.

Each simulated user (sim.users.WeightedUser: routes from hidden cost weights, the four
strategies in turn) has one learning session per mode: EPISODES episodes, easy and hard
tasks in turn (a new scene each), a fraction WRONG_STARTS of them starting with the robot sure
of a wrong goal (prior 0.9 on it: the user must fight it). Cost learning is the goal-learner's
own step (learners/costs/goal_learning.py, `OnlineLearning`: the rejection rule, a prequential
score of each kept demo under every candidate, one max-margin re-solve, the selection of the
candidate served), and each episode is predicted by the candidate served then, the wrong
start's prior on top. Adaptive reads, before each episode, the scene's difficulty prior and
the predictor's track record with the user so far (updated after each episode from its
scores under the live predictor, as the goal-learner's `<user>/feedback/record` is).

Per cell (difficulty x right|wrong x mode): mean completion time (a time-out counts as
MAX_TIME), success rate, mean alpha over the ticks, demos rejected. After the session, the
held-out accuracy (as in `assist bench learning`: the fraction of ticks the argmax is the
goal, on unassisted episodes of the same user in scenes the session never had) of the learned
weights (`learned_accuracy`) and of the candidate served at the end (`served_accuracy`).
`total_time_ratio.<fixed mode>`: adaptive's total time over that mode's, with a 95% interval
from resampling users (their sessions in pairs): whether a difference between totals is more
than which users were drawn. `adaptive_within_5pct_of_best` compares each cell with the best
of the four fixed modes; `adaptive_below_both` the totals with timid's and aggressive's;
`adaptive_at_most_aggressive` the totals with the better of aggressive and its yielding twin.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from dataclasses import dataclass

import numpy as np

from bench.common import add_run_flags, run_jobs
from bench.learning import accuracy
from cli.args import integer
from cli.progress import progress_bar
from learners.assist.adaptive import TrackRecord, adaptive_arbitration, task_difficulty
from learners.assist.arbitration import ARBITRATION_MODES, arbitration_from_spec
from learners.assist.assistance import Assistant, StraightLineP
from learners.costs.goal_learning import OnlineLearning
from learners.costs.selection import served_weights
from learners.intent.prediction import GoalPredictor
from learners.training.transparency import scores
from sim.episode import run_episode
from sim.users import STRATEGIES, WeightedUser, sample_true_weights, sample_user
from sim.world import open_world

FIXED = {  # a fixed mode's key in the figures, and its arbitration spec
    "timid": "timid",
    "aggressive": "aggressive",
    "timid_yield": "timid:yield",
    "aggressive_yield": "aggressive:yield",
}
MODES = (*FIXED, "adaptive")
AGGRESSIVE = ("aggressive", "aggressive_yield")  # what adaptive's total must not exceed
KINDS = ("easy", "hard")
CONDITIONS = ("right", "wrong")
WRONG_PRIOR = 0.9
MAX_TIME = 40.0
BOOTSTRAP = 2000


@dataclass(frozen=True)
class ArbitrationConfig:
    users: int = 12
    episodes: int = 20
    wrong_starts: float = 0.3
    held_out: int = 4
    seed: int = 0
    workers: int = 2


@dataclass(frozen=True)
class Task:
    kind: str
    scene_seed: int
    goal_draw: float  # which goal, as a fraction of the scene's goals
    wrong: bool
    wrong_draw: float
    noise_seed: int


def _tasks(rng: np.random.Generator, n: int, wrong_starts: float) -> list[Task]:
    wrong = set(rng.choice(n, size=round(wrong_starts * n), replace=False).tolist())
    return [
        Task(
            KINDS[k % 2],
            int(rng.integers(2**31)),
            float(rng.random()),
            k in wrong,
            float(rng.random()),
            int(rng.integers(2**31)),
        )
        for k in range(n)
    ]


def _predictor(scene, weights, routes: bool, prior=None) -> GoalPredictor:
    """The served candidate's predictor (learners/costs/goal_learning.py `predictor_for`), with a
    wrong start's prior."""
    obstacles = scene.obstacles if routes else None
    return GoalPredictor(scene.goal_set(), weights, prior=prior, obstacles=obstacles)


def run_user(job: tuple[int, ArbitrationConfig]) -> dict:
    """One user's sessions (one per mode) and the held-out scores of what each learned and
    served."""
    index, config = job
    strategy = STRATEGIES[index % len(STRATEGIES)]
    rng = np.random.default_rng([config.seed, index])
    params = sample_user(strategy, rng)
    true_weights = sample_true_weights(strategy, rng)
    tasks = _tasks(rng, config.episodes, config.wrong_starts)
    held_out = _tasks(rng, config.held_out, 0.0)
    sessions = {mode: run_session(params, true_weights, tasks, mode) for mode in MODES}
    held = [_held_out_episode(params, true_weights, task) for task in held_out]
    for session in sessions.values():
        model = session.pop("model")  # the user's model version at the session's end
        learned = np.asarray(model["weights"])
        served, routes = served_weights(model)
        session["accuracy"] = float(np.mean([accuracy(d, s, learned) for s, d in held]))
        session["served_accuracy"] = float(
            np.mean([accuracy(d, s, served, routes=routes) for s, d in held])
        )
        session["weights"], session["served"] = model["weights"], model["served"]
    return {"strategy": strategy, "sessions": sessions}


def _goal_of(draw: float, n: int) -> int:
    return min(n - 1, int(draw * n))


def run_session(params, true_weights, tasks: list[Task], mode: str) -> dict:
    """One user's session in one mode: its episodes' rows and the model learned at its end."""
    learning = OnlineLearning()
    record = TrackRecord()
    rows = []
    for task in tasks:
        world = open_world(task.scene_seed, task.kind)
        try:
            scene = world.scene
            n = len(scene.objects)
            goal = _goal_of(task.goal_draw, n)
            prior = None
            if task.wrong:
                others = [g for g in range(n) if g != goal]
                wrong = others[_goal_of(task.wrong_draw, len(others))]
                prior = np.full(n, (1 - WRONG_PRIOR) / (n - 1))
                prior[wrong] = WRONG_PRIOR
            if mode == "adaptive":
                arbitration = adaptive_arbitration(task_difficulty(scene).value, record)
            else:
                arbitration = arbitration_from_spec(FIXED[mode])
            model = learning.params()  # what the goal-learner would serve now
            weights, routes = served_weights(model)
            assistant = Assistant(
                _predictor(scene, weights, routes, prior),
                arbitration,
                StraightLineP(scene.goal_set()),
            )
            rng = np.random.default_rng(task.noise_seed)
            user = WeightedUser(params, scene, goal, rng, true_weights, world.control_dt)
            demo = run_episode(world, assistant, user, MAX_TIME)
        finally:
            world.close()
        success = demo["outcome"] == "closed" and demo["at_goal"] == goal
        weight = learning.step(demo, scene).weight
        if demo["at_goal"] is not None and demo["ticks"]:
            s = scores(demo["posterior"], demo["at_goal"])
            record = record.updated(s.right, s.settled_at, s.confidently_wrong)
        rows.append(
            {
                "kind": task.kind,
                "condition": "wrong" if task.wrong else "right",
                "time_s": demo["ticks"] * demo["dt"] if success else MAX_TIME,
                "success": success,
                "alpha": float(np.mean(demo["alpha"])) if demo["ticks"] else 0.0,
                "rejected": weight == 0,
                "arbitration": arbitration.name,
                "served": model["served"],  # the candidate that predicted the episode
            }
        )
    return {"episodes": rows, "model": learning.params()}


def _held_out_episode(params, true_weights, task: Task):
    """An unassisted episode of the user in a scene of its own: (scene, demo with its goal)."""
    world = open_world(task.scene_seed, task.kind)
    try:
        scene = world.scene
        goal = _goal_of(task.goal_draw, len(scene.objects))
        goals = scene.goal_set()
        assistant = Assistant(GoalPredictor(goals), ARBITRATION_MODES["none"], StraightLineP(goals))
        rng = np.random.default_rng(task.noise_seed)
        user = WeightedUser(params, scene, goal, rng, true_weights, world.control_dt)
        demo = run_episode(world, assistant, user, MAX_TIME)
    finally:
        world.close()
    demo["goal"] = goal
    return scene, demo


def _mean(rows: list[dict], key: str) -> float | None:
    return float(np.mean([e[key] for e in rows])) if rows else None


def _total_ratio(results: list[dict], fixed: str, seed: int) -> dict:
    """Adaptive's total time over a fixed mode's, and its 95% interval over users resampled."""
    per_user = np.array(
        [
            [
                sum(e["time_s"] for e in r["sessions"][mode]["episodes"])
                for mode in ("adaptive", fixed)
            ]
            for r in results
        ]
    )
    picks = np.random.default_rng(seed).integers(len(results), size=(BOOTSTRAP, len(results)))
    sums = per_user[picks].sum(axis=1)
    low, high = np.percentile(sums[:, 0] / sums[:, 1], [2.5, 97.5])
    ratio = per_user[:, 0].sum() / per_user[:, 1].sum()
    return {"ratio": float(ratio), "ci95": [float(low), float(high)]}


def summarize(results: list[dict], config: ArbitrationConfig) -> dict:
    cells: dict = {}
    for kind in KINDS:
        for condition in CONDITIONS:
            for mode in MODES:
                rows = [
                    e
                    for r in results
                    for e in r["sessions"][mode]["episodes"]
                    if e["kind"] == kind and e["condition"] == condition
                ]
                cells.setdefault(kind, {}).setdefault(condition, {})[mode] = {
                    "time_s": _mean(rows, "time_s"),
                    "success_rate": _mean(rows, "success"),
                    "alpha_mean": _mean(rows, "alpha"),
                    "rejected": int(sum(e["rejected"] for e in rows)),
                    "episodes": len(rows),
                }
    total = {
        mode: float(sum(e["time_s"] for r in results for e in r["sessions"][mode]["episodes"]))
        for mode in MODES
    }
    within = {
        f"{kind}.{condition}": cell["adaptive"]["time_s"]
        <= 1.05 * min(cell[m]["time_s"] for m in FIXED)
        for kind in KINDS
        for condition in CONDITIONS
        if (cell := cells[kind][condition])["adaptive"]["episodes"]
    }
    return {
        "cells": cells,
        "total_time_s": total,
        "learned_accuracy": {
            mode: float(np.mean([r["sessions"][mode]["accuracy"] for r in results]))
            for mode in MODES
        },
        "served_accuracy": {
            mode: float(np.mean([r["sessions"][mode]["served_accuracy"] for r in results]))
            for mode in MODES
        },
        "total_time_ratio": {fixed: _total_ratio(results, fixed, config.seed) for fixed in FIXED},
        "adaptive_within_5pct_of_best": within,
        "adaptive_below_both": total["adaptive"] < min(total["timid"], total["aggressive"]),
        "adaptive_at_most_aggressive": total["adaptive"] <= min(total[m] for m in AGGRESSIVE),
        "config": {k: v for k, v in dataclasses.asdict(config).items() if k != "workers"},
    }


def run(config: ArbitrationConfig, progress=None) -> tuple[dict, list[dict]]:
    jobs = [(i, config) for i in range(config.users)]
    results = run_jobs(run_user, jobs, config.workers, progress)
    return summarize(results, config), results


def plot(figures: dict, path: str) -> None:
    """Completion time per cell and mode."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(9, 4))
    labels = [f"{k}\n{c}" for k in KINDS for c in CONDITIONS]
    x = np.arange(len(labels))
    width = 0.8 / len(MODES)
    for i, mode in enumerate(MODES):
        times = [figures["cells"][k][c][mode]["time_s"] for k in KINDS for c in CONDITIONS]
        ax.bar(x + (i - (len(MODES) - 1) / 2) * width, times, width, label=mode)
    ax.set_xticks(x, labels)
    ax.set_ylabel("mean completion time, s (time-outs at 40)")
    ax.set_title("Arbitrating while the robot learns")
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    defaults = ArbitrationConfig()
    parser.add_argument("--users", type=integer(1), default=defaults.users, help="users (12)")
    parser.add_argument(
        "--episodes", type=integer(2), default=defaults.episodes, help="episodes per session (20)"
    )
    add_run_flags(parser, defaults.seed, defaults.workers, "arbitration.png", "the cells")


def main(options: argparse.Namespace) -> dict:
    config = ArbitrationConfig(
        users=options.users, episodes=options.episodes, seed=options.seed, workers=options.workers
    )
    print(
        f"assist bench arbitration: {config.users} users, a session of {config.episodes} "
        f"episodes per mode ({', '.join(MODES)})",
        file=sys.stderr,
    )
    with progress_bar(config.users, options.no_progress, "user", "arbitration") as bar:
        figures, _ = run(config, progress=bar)
    if options.plot:
        plot(figures, options.plot)
        figures["plot"] = options.plot
    return figures


def _cell(cell: dict) -> str:
    """Time, success rate, mean alpha and demos rejected, in 22 characters."""
    return (
        f"{cell['time_s']:>7.2f}s {cell['success_rate']:>4.2f} "
        f"a{cell['alpha_mean']:.2f} r{cell['rejected']:<2}"
    )


def report(figures: dict) -> list[str]:
    lines = [f"{'cell':<12} " + " ".join(f"{m:>22}" for m in MODES)]
    for kind in KINDS:
        for condition in CONDITIONS:
            row = figures["cells"][kind][condition]
            lines.append(f"{kind + '/' + condition:<12} " + " ".join(_cell(row[m]) for m in MODES))
    lines.append(f"total time s: {figures['total_time_s']}")
    for fixed, r in figures["total_time_ratio"].items():
        low, high = r["ci95"]
        lines.append(f"adaptive / {fixed} total: {r['ratio']:.3f} (95% {low:.3f} to {high:.3f})")
    lines.append(f"learned accuracy: {figures['learned_accuracy']}")
    lines.append(f"served accuracy: {figures['served_accuracy']}")
    lines.append(
        f"adaptive within 5% of the best fixed mode per cell: "
        f"{figures['adaptive_within_5pct_of_best']}"
    )
    lines.append(
        f"adaptive below timid and aggressive over the session: {figures['adaptive_below_both']}"
    )
    lines.append(
        f"adaptive at most aggressive and aggressive_yield over the session: "
        f"{figures['adaptive_at_most_aggressive']}"
    )
    if "plot" in figures:
        lines.append(f"plot: {figures['plot']}")
    return lines
