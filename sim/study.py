"""A simulated user study of assistance: every strategy, difficulty, arbitration mode, and a
right- and a wrong-prediction condition, on scenes drawn anew from the seed.

Design: for each difficulty and scene, one new user of every strategy (their own speed,
noise and habits), one goal drawn at random. Each user does the task under every mode in
both conditions with the same noise seed, so modes are compared on paired episodes. In the
*wrong* condition the user first heads for another object (the decoy) and changes their mind
after 45% of the way there, so the robot's early belief points at the wrong goal.

The jobs (one per scene) run in worker processes, each with its own physics client.
"""

from __future__ import annotations

import multiprocessing
from collections.abc import Callable, Iterator
from dataclasses import asdict, dataclass, field

import numpy as np

from learners.arbitration import ARBITRATION_MODES
from learners.prediction import GoalPredictor
from sim.episode import Trace, run_episode
from sim.scenes import DIFFICULTIES
from sim.users import STRATEGIES, UserParams, sample_user
from sim.world import open_world

CONDITIONS = ("right", "wrong")
TRACE_CELL = ("easy", "axis", "right", "none")


@dataclass(frozen=True)
class StudyConfig:
    seed: int = 0
    scenes: int = 12
    modes: tuple[str, ...] = ("none", "timid", "aggressive")
    strategies: tuple[str, ...] = STRATEGIES
    difficulties: tuple[str, ...] = DIFFICULTIES
    max_time: float = 40.0
    workers: int = 2
    gui: bool = False

    def __post_init__(self) -> None:
        for mode in self.modes:
            if mode not in ARBITRATION_MODES:
                raise ValueError(f"unknown mode {mode!r}; choose from {sorted(ARBITRATION_MODES)}")
        for strategy in self.strategies:
            if strategy not in STRATEGIES:
                raise ValueError(f"unknown strategy {strategy!r}; choose from {STRATEGIES}")
        if self.scenes < 1 or self.workers < 1 or self.max_time <= 0:
            raise ValueError("scenes and workers must be >= 1 and max_time > 0")

    @property
    def episodes(self) -> int:
        per_scene = len(self.strategies) * len(CONDITIONS) * len(self.modes)
        return len(self.difficulties) * self.scenes * per_scene


@dataclass
class EpisodeRecord:
    difficulty: str
    scene: int
    strategy: str
    condition: str
    mode: str
    goals: int
    success: bool
    time_s: float
    frac_correct: float
    settled_at: float

    @classmethod
    def of(cls, difficulty, scene, strategy, condition, mode, goals, result) -> EpisodeRecord:
        """The record of an episode's result (anything with success, time_s, frac_correct
        and settled_at: an in-process EpisodeResult or an outcome read from a demo)."""
        return cls(
            difficulty,
            scene,
            strategy,
            condition,
            mode,
            goals,
            result.success,
            result.time_s,
            result.frac_correct,
            result.settled_at,
        )


@dataclass
class StudyResult:
    config: StudyConfig
    records: list[EpisodeRecord] = field(default_factory=list)
    trace: Trace | None = None


def scene_seed(config: StudyConfig, difficulty: str, scene: int) -> int:
    return config.seed * 10_000 + scene * 10 + config.difficulties.index(difficulty)


@dataclass(frozen=True)
class UserPlan:
    """One simulated user of a scene: who they are, what they reach for, the decoy they
    head for first in the wrong condition, and the seed of their noise."""

    strategy: str
    params: UserParams
    goal: int
    decoy: int
    noise_seed: int


def plan_user(
    config: StudyConfig, difficulty: str, scene: int, s: int, strategy: str, n_goals: int
) -> UserPlan:
    rng = np.random.default_rng([config.seed, scene, s, config.difficulties.index(difficulty)])
    params = sample_user(strategy, rng)
    goal = int(rng.integers(n_goals))
    decoy = int((goal + 1 + rng.integers(n_goals - 1)) % n_goals)
    return UserPlan(strategy, params, goal, decoy, int(rng.integers(2**31)))


def episode_cells(config: StudyConfig) -> list[tuple[str, str]]:
    """(condition, mode) of every episode a user does, in order."""
    return [(c, m) for c in CONDITIONS for m in config.modes]


def run_scene(config: StudyConfig, difficulty: str, scene: int):
    """Every episode of one scene, in this process; returns (records, trace or None)."""
    world = open_world(scene_seed(config, difficulty, scene), difficulty, gui=config.gui)
    predictor = GoalPredictor(world.scene.goal_set())
    n_goals = len(world.scene.objects)
    records, trace = [], None
    try:
        for s, strategy in enumerate(config.strategies):
            plan = plan_user(config, difficulty, scene, s, strategy, n_goals)
            for condition, mode in episode_cells(config):
                keep = scene == 0 and (difficulty, strategy, condition, mode) == TRACE_CELL
                result = run_episode(
                    world,
                    predictor,
                    plan.params,
                    plan.goal,
                    ARBITRATION_MODES[mode],
                    plan.noise_seed,
                    decoy=plan.decoy if condition == "wrong" else None,
                    max_time=config.max_time,
                    keep_trace=keep,
                    realtime=config.gui,
                )
                if keep:
                    trace = result.trace
                records.append(
                    EpisodeRecord.of(difficulty, scene, strategy, condition, mode, n_goals, result)
                )
    finally:
        world.close()
    return records, trace


def _run_job(job):
    return run_scene(*job)


def run_study(config: StudyConfig, on_progress: Callable[[int], None] | None = None) -> StudyResult:
    """Run every scene job (in `config.workers` processes) and collect the records."""
    jobs = [(config, d, s) for d in config.difficulties for s in range(config.scenes)]
    result = StudyResult(config)
    for records, trace in _results(jobs, config.workers):
        result.records.extend(records)
        if trace is not None:
            result.trace = trace
        if on_progress is not None:
            on_progress(len(records))
    result.records.sort(key=lambda r: (r.difficulty, r.scene, r.strategy, r.condition, r.mode))
    return result


def _results(jobs, workers: int) -> Iterator:
    if workers == 1:
        yield from map(_run_job, jobs)
        return
    context = multiprocessing.get_context("spawn")
    with context.Pool(workers) as pool:
        yield from pool.imap_unordered(_run_job, jobs)


def _mean(records: list[EpisodeRecord], name: str) -> float:
    return float(np.mean([getattr(r, name) for r in records])) if records else float("nan")


def summarize(result: StudyResult) -> dict:
    """The study's figures as one JSON-ready dict (see docs/demo.md for each key)."""
    config = result.config
    recs = result.records

    def select(**where) -> list[EpisodeRecord]:
        return [r for r in recs if all(getattr(r, k) == v for k, v in where.items())]

    prediction = {
        d: {
            s: {
                "frac_correct": _mean(cell, "frac_correct"),
                "settled_at": _mean(cell, "settled_at"),
                "n": len(cell),
            }
            for s in config.strategies
            if (cell := select(difficulty=d, strategy=s, condition="right", mode="none"))
        }
        for d in config.difficulties
    }
    arbitration = {
        d: {
            c: {
                m: {
                    "time_s": _mean(cell, "time_s"),
                    "success_rate": _mean(cell, "success"),
                    "frac_correct": _mean(cell, "frac_correct"),
                    "n": len(cell),
                }
                for m in config.modes
                if (cell := select(difficulty=d, condition=c, mode=m))
            }
            for c in CONDITIONS
        }
        for d in config.difficulties
    }
    cells = []
    for d in config.difficulties:
        for s in config.strategies:
            for c in CONDITIONS:
                for m in config.modes:
                    cell = select(difficulty=d, strategy=s, condition=c, mode=m)
                    cells.append(
                        {
                            "difficulty": d,
                            "strategy": s,
                            "condition": c,
                            "mode": m,
                            "n": len(cell),
                            "success_rate": _mean(cell, "success"),
                            "time_s": _mean(cell, "time_s"),
                            "frac_correct": _mean(cell, "frac_correct"),
                            "settled_at": _mean(cell, "settled_at"),
                        }
                    )
    summary = {
        "config": {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(config).items()},
        "episodes": len(recs),
        "prediction": prediction,
        "arbitration": arbitration,
        "cells": cells,
    }
    summary["targets"] = targets(summary)
    return summary


def targets(summary: dict) -> dict:
    """The issue's figures, each with its value and whether it is met (None when the run
    lacks the cells it needs)."""
    out = {}
    direct = summary["prediction"].get("easy", {}).get("direct")
    if direct:
        out["easy_direct_frac_correct>=0.8"] = _target(
            direct["frac_correct"], direct["frac_correct"] >= 0.8
        )
        out["easy_direct_settled_at<0.4"] = _target(
            direct["settled_at"], direct["settled_at"] < 0.4
        )
    hard = summary["arbitration"].get("hard", {})
    right, wrong = hard.get("right", {}), hard.get("wrong", {})
    if "aggressive" in right and "none" in right:
        ratio = right["aggressive"]["time_s"] / right["none"]["time_s"]
        out["hard_right_aggressive/none<=0.7"] = _target(ratio, ratio <= 0.7)
    if "timid" in wrong and "aggressive" in wrong:
        ratio = wrong["timid"]["time_s"] / wrong["aggressive"]["time_s"]
        out["hard_wrong_timid/aggressive<=1"] = _target(ratio, ratio <= 1.0)
    return out


def _target(value: float, met: bool) -> dict:
    return {"value": float(value), "met": bool(met)}


P_MODES = ("straight", "optimised")
P_DIFFICULTIES = ("hard", "wall")  # tasks with an obstacle in the way


def p_scene_seed(seed: int, difficulty: str, scene: int) -> int:
    """The study's own hard scenes; wall scenes drawn from the seed."""
    if difficulty == "hard":
        return scene_seed(StudyConfig(seed=seed), "hard", scene)
    return seed * 10_000 + scene


def p_user(seed: int, difficulty: str, scene: int, s: int, n_goals: int):
    """The user of strategy STRATEGIES[s] in one scene of the P comparison: their params,
    goal and noise seed (the same in process and through the services)."""
    rng = np.random.default_rng([seed, scene, s, 7, P_DIFFICULTIES.index(difficulty)])
    params = sample_user(STRATEGIES[s], rng)
    return params, int(rng.integers(n_goals)), int(rng.integers(2**31))


def _p_scene(job: tuple[int, str, int]) -> list[dict]:
    """One scene: every strategy once, aggressive assistance, with each P."""
    from sim.planning import PlannedPrediction

    seed, difficulty, scene = job
    world = open_world(p_scene_seed(seed, difficulty, scene), difficulty)
    rows = []
    try:
        for s in range(len(STRATEGIES)):
            params, goal, noise_seed = p_user(seed, difficulty, scene, s, len(world.scene.objects))
            for mode in P_MODES:
                prediction = PlannedPrediction(world.scene) if mode == "optimised" else None
                result = run_episode(
                    world,
                    GoalPredictor(world.scene.goal_set()),
                    params,
                    goal,
                    ARBITRATION_MODES["aggressive"],
                    seed=noise_seed,
                    prediction=prediction,
                )
                rows.append(p_row(difficulty, scene, s, mode, result.success, result.time_s))
    finally:
        world.close()
    return rows


def p_row(difficulty: str, scene: int, s: int, mode: str, success: bool, time_s: float) -> dict:
    return {
        "difficulty": difficulty,
        "scene": scene,
        "strategy": STRATEGIES[s],
        "mode": mode,
        "success": bool(success),
        "time_s": float(time_s),
    }


def compare_predictions(
    scenes: int, seed: int = 0, workers: int = 2, on_progress: Callable[[int], None] | None = None
) -> dict:
    """Hard tasks with an obstacle in the way (the study's hard scenes and wall scenes),
    aggressive assistance, every strategy: success and completion time with the
    straight-line P and with P from the trajectory optimiser, on the same users and seeds.
    In process; services.simulate has the same through the services."""
    rows: list[dict] = []
    jobs = [(seed, d, k) for d in P_DIFFICULTIES for k in range(scenes)]
    workers = max(1, min(workers, len(jobs)))
    if workers == 1:
        results = map(_p_scene, jobs)
    else:
        pool = multiprocessing.get_context("spawn").Pool(workers)
        results = pool.imap_unordered(_p_scene, jobs)
    try:
        for scene_rows in results:
            rows += scene_rows
            if on_progress is not None:
                on_progress(len(scene_rows))
    finally:
        if workers > 1:
            pool.close()
            pool.join()
    return summarize_predictions(rows, scenes)


def summarize_predictions(rows: list[dict], scenes: int) -> dict:
    """Per difficulty and P: episodes, success rate, mean time of the successful ones; and
    the paired ratio of times (optimised over straight, over the episodes both P
    completed: its mean and, less swayed by one long episode, its median); and every
    user's pair of episodes, for the plot."""
    out: dict = {"mode": "aggressive", "scenes": scenes}
    for difficulty in P_DIFFICULTIES:
        mine = [r for r in rows if r["difficulty"] == difficulty]
        if not mine:
            continue
        cell: dict = {}
        for mode in P_MODES:
            these = [r for r in mine if r["mode"] == mode]
            done = [r["time_s"] for r in these if r["success"]]
            cell[mode] = {
                "episodes": len(these),
                "success_rate": float(np.mean([r["success"] for r in these])),
                "time_s_mean": float(np.mean(done)) if done else None,
            }
        by_user: dict = {}
        for r in mine:
            by_user.setdefault((r["scene"], r["strategy"]), {})[r["mode"]] = r
        cell["pairs"] = [
            {
                "scene": scene,
                "strategy": strategy,
                **{f"{m}_s": pair[m]["time_s"] for m in P_MODES},
                **{f"{m}_success": pair[m]["success"] for m in P_MODES},
            }
            for (scene, strategy), pair in sorted(
                by_user.items(), key=lambda item: (item[0][0], STRATEGIES.index(item[0][1]))
            )
            if len(pair) == 2
        ]
        ratios = [
            pair["optimised"]["time_s"] / pair["straight"]["time_s"]
            for pair in by_user.values()
            if len(pair) == 2 and pair["optimised"]["success"] and pair["straight"]["success"]
        ]
        cell["time_ratio_optimised/straight"] = float(np.mean(ratios)) if ratios else None
        cell["time_ratio_median"] = float(np.median(ratios)) if ratios else None
        out[difficulty] = cell
    return out
