"""A simulated user study of assistance: every strategy, difficulty, arbitration mode, and a
right- and a wrong-prediction condition, on scenes drawn anew from the seed; and the
comparison of the robot's two P policies on tasks with an obstacle in the way.

Design: for each difficulty and scene, one new user of every strategy (their own speed,
noise and habits), one goal drawn at random. Each user does the task under every mode in
both conditions with the same noise seed, so modes are compared on paired episodes. In the
*wrong* condition the user first heads for another object (the decoy) and changes their mind
after 45% of the way there, so the robot's early belief points at the wrong goal.

The orchestration is written once: the plans (a `SessionPlan` per simulated user: scene,
user, the episodes they do), the records of what each episode came to, and the summaries.
What executes a session is a runner: `InProcessRunner` below (worker processes, each with
its own physics client) or clients/simulated.py `ServicesRunner` (each simulated user a
Zenoh client of the running services). Both give the same records.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator
from dataclasses import asdict, dataclass, field
from typing import Protocol

import numpy as np

from learners.assist.arbitration import arbitration_from_spec
from learners.assist.assistance import Assistant
from learners.assist.effort import EFFORT_FIGURES
from learners.intent.evaluation import paired_bootstrap
from learners.intent.prediction import GoalPredictor
from learners.intent.scripted import script_of
from learners.motion.limits import merged_window_figures
from sim.episode import EpisodeResult, EpisodeSpec, Trace, result_of, run_episode
from sim.policies import p_policy
from sim.scenes import STUDY_DIFFICULTIES
from sim.users import STRATEGIES, sample_user
from sim.workers import SPAWN, ignore_interrupt

# right: straight for the goal; wrong: the user changes their mind (heads for a decoy first);
# robot_wrong: straight for the goal, the robot made wrong toward the decoy for the first
# part of the way (learners/intent/scripted.py), as the original study made it for people
CONDITIONS = ("right", "wrong", "robot_wrong")
TRACE_CELL = ("easy", "axis", "right", "none")  # the episode whose trace fig. 3 plots
P_DIFFICULTIES = ("hard", "wall")  # tasks with an obstacle in the way, for the P comparison
# the Ps compared there: the legible one is made for a user's observer model, and simulated
# teleoperators read no motion (it is measured by `assist bench legibility`)
COMPARED_POLICIES = ("straight", "optimised")
MIN_INTERVAL = 3  # fewer completed pairs: no bootstrap interval of their mean ratio


@dataclass(frozen=True)
class StudyConfig:
    seed: int = 0
    scenes: int = 12
    modes: tuple[str, ...] = ("none", "timid", "aggressive")
    strategies: tuple[str, ...] = STRATEGIES
    difficulties: tuple[str, ...] = STUDY_DIFFICULTIES
    max_time: float = 40.0
    workers: int = 2
    gui: bool = False

    def __post_init__(self) -> None:
        for mode in self.modes:
            arbitration_from_spec(mode)  # any arbitration the services accept
        for strategy in self.strategies:
            if strategy not in STRATEGIES:
                raise ValueError(
                    f"unknown strategy {strategy!r}; choose from {', '.join(STRATEGIES)}"
                )
        for difficulty in self.difficulties:
            if difficulty not in STUDY_DIFFICULTIES:
                raise ValueError(
                    f"unknown difficulty {difficulty!r}; "
                    f"choose from {', '.join(STUDY_DIFFICULTIES)}"
                )
        if self.scenes < 1:
            raise ValueError(f"scenes must be at least 1, got {self.scenes}")
        if self.workers < 1:
            raise ValueError(f"workers must be at least 1, got {self.workers}")
        if not self.max_time > 0:
            raise ValueError(f"an episode's time limit must be > 0 s, got {self.max_time}")

    @property
    def episodes(self) -> int:
        per_scene = len(self.strategies) * len(CONDITIONS) * len(self.modes)
        return len(self.difficulties) * self.scenes * per_scene


@dataclass(frozen=True)
class SessionPlan:
    """One simulated user's session: the scene (its seed and kind), the robot's P policy,
    the user (drawn from `user_key` once the scene's reachable goals are known, which is
    only once it is built), and the episodes they do, one per (condition, arbitration) cell."""

    name: str  # the user's name over the services
    difficulty: str
    scene: int  # the scene's index in the study
    scene_seed: int
    strategy: str
    user_key: tuple[int, ...]
    cells: tuple[tuple[str, str], ...]
    policy: str = "straight"
    with_decoy: bool = True  # the user plan draws a decoy (the study) or not (the P comparison)
    trace_cell: tuple[str, str] | None = None
    max_time: float = 40.0

    def episodes(self, n_goals: int) -> list[EpisodeSpec]:
        """The user's episodes in a scene of `n_goals` goals."""
        rng = np.random.default_rng(list(self.user_key))
        params = sample_user(self.strategy, rng)
        goal = int(rng.integers(n_goals))
        decoy = int((goal + 1 + rng.integers(n_goals - 1)) % n_goals) if self.with_decoy else None
        noise_seed = int(rng.integers(2**31))
        return [
            EpisodeSpec(
                params,
                goal,
                mode,
                noise_seed,
                decoy if condition == "wrong" else None,
                keep_trace=(condition, mode) == self.trace_cell,
                robot_wrong=decoy if condition == "robot_wrong" else None,
            )
            for condition, mode in self.cells
        ]


@dataclass(frozen=True)
class SessionOutcome:
    """A session a runner ran: its plan, how many goals its scene had, each episode's result."""

    plan: SessionPlan
    goals: int
    results: list[EpisodeResult]


class Runner(Protocol):
    """Executes sessions; yields each one's outcome as it completes, in any order."""

    def run(self, plans: list[SessionPlan]) -> Iterator[SessionOutcome]: ...


@dataclass(frozen=True)
class EpisodeRecord:
    """One episode of a study: whose (the session plan's name), its cell, what it came to."""

    user: str
    difficulty: str
    scene: int
    strategy: str
    condition: str
    mode: str
    policy: str
    goals: int
    result: EpisodeResult


@dataclass
class StudyResult:
    config: StudyConfig
    records: list[EpisodeRecord] = field(default_factory=list)
    trace: Trace | None = None


def collect(
    outcomes: Iterable[SessionOutcome], on_progress: Callable[[int], None] | None = None
) -> tuple[list[EpisodeRecord], Trace | None]:
    """Every episode of the outcomes as a record, in a fixed order, and the kept trace."""
    records: list[EpisodeRecord] = []
    trace = None
    for outcome in outcomes:
        plan = outcome.plan
        for (condition, mode), episode in zip(plan.cells, outcome.results, strict=True):
            records.append(
                EpisodeRecord(
                    plan.name,
                    plan.difficulty,
                    plan.scene,
                    plan.strategy,
                    condition,
                    mode,
                    plan.policy,
                    outcome.goals,
                    episode,
                )
            )
            if episode.trace is not None:
                trace = episode.trace
        if on_progress is not None:
            on_progress(len(outcome.results))
    records.sort(key=lambda r: (r.difficulty, r.scene, r.strategy, r.condition, r.mode, r.policy))
    return records, trace


# --- the study ---------------------------------------------------------------------------------


def scene_seed(config: StudyConfig, difficulty: str, scene: int) -> int:
    return config.seed * 10_000 + scene * 10 + config.difficulties.index(difficulty)


def _plans(
    name: str,
    difficulties: tuple[str, ...],
    scenes: int,
    scene_seed_of: Callable[[str, int], int],
    user_key_of: Callable[[str, int, int], tuple[int, ...]],
    cells: tuple[tuple[str, str], ...],
    strategies: tuple[str, ...] = STRATEGIES,
    policies: tuple[str, ...] = ("straight",),
    trace_of: Callable[[str, int, str], tuple[str, str] | None] = lambda d, k, s: None,
    **options,
) -> list[SessionPlan]:
    """A session for each user (a strategy) of each scene, and each P policy."""
    return [
        SessionPlan(
            name=f"{name}-{difficulty}-{scene}-{strategy}-{policy}",
            difficulty=difficulty,
            scene=scene,
            scene_seed=scene_seed_of(difficulty, scene),
            strategy=strategy,
            user_key=user_key_of(difficulty, scene, s),
            cells=cells,
            policy=policy,
            trace_cell=trace_of(difficulty, scene, strategy),
            **options,
        )
        for difficulty in difficulties
        for scene in range(scenes)
        for s, strategy in enumerate(strategies)
        for policy in policies
    ]


def study_plans(config: StudyConfig) -> list[SessionPlan]:
    def traced(difficulty: str, scene: int, strategy: str) -> tuple[str, str] | None:
        first = scene == 0 and (difficulty, strategy) == TRACE_CELL[:2]
        return TRACE_CELL[2:] if first else None

    return _plans(
        f"sim-{config.seed}",
        config.difficulties,
        config.scenes,
        lambda difficulty, scene: scene_seed(config, difficulty, scene),
        lambda d, scene, s: (config.seed, scene, s, config.difficulties.index(d)),
        tuple((c, m) for c in CONDITIONS for m in config.modes),
        config.strategies,
        trace_of=traced,
        max_time=config.max_time,
    )


def run_study(
    config: StudyConfig, runner: Runner, on_progress: Callable[[int], None] | None = None
) -> StudyResult:
    """Every session of the study, executed by `runner`."""
    records, trace = collect(runner.run(study_plans(config)), on_progress)
    return StudyResult(config, records, trace)


def _mean(records: list[EpisodeRecord], name: str) -> float:
    values = [getattr(r.result, name) for r in records]
    return float(np.mean(values)) if values else float("nan")


def _figures(cell: list[EpisodeRecord], names: tuple[str, ...]) -> dict:
    return {**{name: _mean(cell, name) for name in names}, "n": len(cell)}


def _ci95(cell: list[EpisodeRecord], name: str) -> float | None:
    """Half the width of the mean's 95% interval (normal approximation); None below 2."""
    values = np.array([getattr(r.result, name) for r in cell], dtype=float)
    if len(values) < 2:
        return None
    return float(1.96 * values.std(ddof=1) / np.sqrt(len(values)))


def summarize(result: StudyResult) -> dict:
    """The study's figures as one JSON-ready dict (see docs/demo.md for each key)."""
    config = result.config
    recs = result.records

    def select(**where) -> list[EpisodeRecord]:
        return [r for r in recs if all(getattr(r, k) == v for k, v in where.items())]

    prediction = {
        d: {
            s: _figures(cell, ("frac_correct", "settled_at"))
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
                    "time_s_ci95": _ci95(cell, "time_s"),
                    "timeouts": sum(not r.result.closed for r in cell),
                    "success_rate": _mean(cell, "success"),
                    "frac_correct": _mean(cell, "frac_correct"),
                    **{name: _mean(cell, name) for name in EFFORT_FIGURES},
                    "n": len(cell),
                }
                for m in config.modes
                if (cell := select(difficulty=d, condition=c, mode=m))
            }
            for c in CONDITIONS
        }
        for d in config.difficulties
    }
    cells = [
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
            **{name: _mean(cell, name) for name in EFFORT_FIGURES},
        }
        for d in config.difficulties
        for s in config.strategies
        for c in CONDITIONS
        for m in config.modes
        for cell in [select(difficulty=d, strategy=s, condition=c, mode=m)]
    ]
    summary = {
        "config": {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(config).items()},
        "episodes": len(recs),
        "prediction": prediction,
        "arbitration": arbitration,
        "cells": cells,
    }
    paired = {
        f"{m}_minus_aggressive": paired_differences(recs, config, m)
        for m in config.modes
        if m.startswith("hindsight") and "aggressive" in config.modes
    }
    if paired:
        summary["paired"] = paired
    summary["limits"] = limit_figures(recs)
    summary["targets"] = targets(summary)
    return summary


def limit_figures(records: list[EpisodeRecord]) -> dict:
    """The arm's motion in every episode that recorded its joints, against its limits: the
    episodes' window counts summed and their worst values (learners/motion/limits.py)."""
    runs = [r.result.limits for r in records if r.result.limits is not None]
    return {"episodes": len(runs), **merged_window_figures(runs)}


LIMIT_COUNTS = ("position", "velocity", "acceleration", "jerk")


PAIRED_FIGURES = ("time_s", "input_integral", "idle_s", "robot_share")


def paired_differences(
    records: list[EpisodeRecord], config: StudyConfig, mode: str, seed: int = 0
) -> dict:
    """Per difficulty and condition, `mode` minus aggressive blending over the same users
    (each user does both on the same noise): the mean difference of each of PAIRED_FIGURES
    with its 95% bootstrap interval over users (time-outs count at the limit, as in the
    means), how many pairs each mode completed, and the same differences over the pairs
    both completed (`both_completed`)."""
    out: dict = {}
    for d in config.difficulties:
        out[d] = {}
        for c in CONDITIONS:
            pairs: dict = {}
            for r in records:
                if r.difficulty == d and r.condition == c and r.mode in (mode, "aggressive"):
                    pairs.setdefault((r.scene, r.strategy), {})[r.mode] = r.result
            both = [p for p in pairs.values() if len(p) == 2]
            if not both:
                continue
            cell: dict = {"pairs": len(both)}
            for name in PAIRED_FIGURES:
                differences = np.array(
                    [getattr(p[mode], name) - getattr(p["aggressive"], name) for p in both]
                )
                mean, low, high = paired_bootstrap(differences, seed)
                cell[name] = {
                    "mean": mean,
                    "ci95": [low, high] if len(both) >= MIN_INTERVAL else None,
                }
            cell["completed"] = {m: sum(p[m].success for p in both) for m in (mode, "aggressive")}
            done = [p for p in both if p[mode].success and p["aggressive"].success]
            cell["both_completed"] = {"pairs": len(done)}
            for name in PAIRED_FIGURES if done else ():
                differences = np.array(
                    [getattr(p[mode], name) - getattr(p["aggressive"], name) for p in done]
                )
                mean, low, high = paired_bootstrap(differences, seed)
                cell["both_completed"][name] = {
                    "mean": mean,
                    "ci95": [low, high] if len(done) >= MIN_INTERVAL else None,
                }
            out[d][c] = cell
    return out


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
    robot_wrong = hard.get("robot_wrong", {})
    if "timid" in robot_wrong and "aggressive" in robot_wrong:  # the abstract's shape
        ratio = robot_wrong["timid"]["time_s"] / robot_wrong["aggressive"]["time_s"]
        out["hard_robot_wrong_timid/aggressive<=1"] = _target(ratio, ratio <= 1.0)
    if "hindsight" in right and "aggressive" in right:  # hindsight beside blending
        h, a = right["hindsight"], right["aggressive"]
        ratio = h["time_s"] / a["time_s"]
        out["hard_right_hindsight/aggressive_time<=1"] = _target(ratio, ratio <= 1.0)
        ratio = h["input_integral"] / a["input_integral"]
        out["hard_right_hindsight/aggressive_input<=0.8"] = _target(ratio, ratio <= 0.8)
    easy = summary["arbitration"].get("easy", {}).get("right", {})
    if "hindsight" in easy and "timid" in easy:
        ratio = easy["hindsight"]["input_integral"] / easy["timid"]["input_integral"]
        out["easy_right_hindsight/timid_input<1"] = _target(ratio, ratio < 1.0)
    shortfalls = [
        cell["hindsight"]["success_rate"] - cell["aggressive"]["success_rate"]
        for conditions in summary["arbitration"].values()
        for cell in conditions.values()
        if "hindsight" in cell and "aggressive" in cell
    ]
    if shortfalls:  # the worst cell's hindsight success minus aggressive's
        out["hindsight_success>=aggressive_every_cell"] = _target(
            min(shortfalls), min(shortfalls) >= 0.0
        )
    for name in LIMIT_COUNTS:
        if f"{name}_violations" in summary.get("limits", {}):
            count = summary["limits"][f"{name}_violations"]
            out[f"limits.{name}_violations==0"] = _target(count, count == 0)
    return out


def _target(value: float, met: bool) -> dict:
    return {"value": float(value), "met": bool(met)}


# --- the P comparison ---------------------------------------------------------------------------


def p_scene_seed(seed: int, difficulty: str, scene: int) -> int:
    """The study's own hard scenes; wall scenes drawn from the seed."""
    if difficulty == "hard":
        return scene_seed(StudyConfig(seed=seed), "hard", scene)
    return seed * 10_000 + scene


def policy_plans(scenes: int, seed: int = 0) -> list[SessionPlan]:
    """Every strategy once per scene, aggressive assistance, a session with each P policy:
    the same users, goals and seeds with either."""
    return _plans(
        f"p-{seed}",
        P_DIFFICULTIES,
        scenes,
        lambda difficulty, scene: p_scene_seed(seed, difficulty, scene),
        lambda d, scene, s: (seed, scene, s, 7, P_DIFFICULTIES.index(d)),
        (("right", "aggressive"),),
        policies=COMPARED_POLICIES,
        with_decoy=False,
    )


def run_policies(
    scenes: int,
    runner: Runner,
    seed: int = 0,
    on_progress: Callable[[int], None] | None = None,
) -> list[EpisodeRecord]:
    """Success and completion time with the straight-line P and with P from the trajectory
    optimiser, on tasks with an obstacle in the way (the study's hard scenes and wall
    scenes), the same users and seeds with each: every episode's record."""
    records, _ = collect(runner.run(policy_plans(scenes, seed)), on_progress)
    return records


def check_plans(config: StudyConfig, users: int, p_scenes: int) -> list[SessionPlan]:
    """A short segment of the study (the first `users` strategies of each difficulty's first
    scene) and, with a P comparison, its first wall user with each P: what the demo runs
    again through the services to show they give the same episodes."""
    study = [
        p for p in study_plans(config) if p.scene == 0 and p.strategy in config.strategies[:users]
    ]
    policies = [
        p
        for p in policy_plans(1, config.seed)
        if p.difficulty == "wall" and p.strategy == STRATEGIES[0]
    ]
    return study + (policies if p_scenes and users else [])


def compare_records(reference: list[EpisodeRecord], records: list[EpisodeRecord]) -> dict:
    """Whether each episode of `records` came to exactly what its cell's episode in
    `reference` did (success, time, every tick's prediction): run by another runner, the
    same episode must be the same."""

    def cell(r: EpisodeRecord) -> tuple:
        return (r.user, r.condition, r.mode)

    def figures(r: EpisodeRecord) -> tuple:
        e = r.result
        return (e.success, e.ticks, e.time_s, e.frac_correct, e.settled_at)

    known = {cell(r): figures(r) for r in reference}
    different = [
        {"cell": list(cell(r)), "expected": known.get(cell(r)), "got": figures(r)}
        for r in records
        if known.get(cell(r)) != figures(r)
    ]
    return {"episodes": len(records), "same": len(records) - len(different), "different": different}


def summarize_policies(records: list[EpisodeRecord], scenes: int) -> dict:
    """Per difficulty and P: episodes, success rate, mean time of the successful ones; and
    the paired ratio of times (optimised over straight, over the episodes both P
    completed: its mean and, less swayed by one long episode, its median); and every
    user's pair of episodes, for the plot."""
    out: dict = {"mode": "aggressive", "scenes": scenes}
    for difficulty in P_DIFFICULTIES:
        mine = [r for r in records if r.difficulty == difficulty]
        if not mine:
            continue
        cell: dict = {}
        for policy in COMPARED_POLICIES:
            these = [r.result for r in mine if r.policy == policy]
            done = [r.time_s for r in these if r.success]
            cell[policy] = {
                "episodes": len(these),
                "success_rate": float(np.mean([r.success for r in these])),
                "time_s_mean": float(np.mean(done)) if done else None,
            }
        by_user: dict = {}
        for r in mine:
            by_user.setdefault((r.scene, r.strategy), {})[r.policy] = r.result
        cell["pairs"] = [
            {
                "scene": scene,
                "strategy": strategy,
                **{f"{p}_s": pair[p].time_s for p in COMPARED_POLICIES},
                **{f"{p}_success": pair[p].success for p in COMPARED_POLICIES},
            }
            for (scene, strategy), pair in sorted(
                by_user.items(), key=lambda item: (item[0][0], STRATEGIES.index(item[0][1]))
            )
            if len(pair) == len(COMPARED_POLICIES)
        ]
        stats = paired_ratios(cell["pairs"])
        cell["time_ratio_optimised/straight"] = stats["mean_ratio"]
        cell["time_ratio_median"] = stats["median_ratio"]
        cell["time_ratio_ci95"] = stats["ratio_ci"]
        cell["failed_pairs"] = stats["failed_pairs"]
        out[difficulty] = cell
    return out


def paired_ratios(pairs: list[dict], seed: int = 0) -> dict:
    """The optimised P's time over the straight-line P's, per user, over the pairs both
    completed: n, the mean with its 95% bootstrap interval (None under MIN_INTERVAL pairs),
    the median; and the pairs where either failed, which have no ratio (a time-out's 40 s
    is the limit, not a time)."""
    done = [p for p in pairs if p["straight_success"] and p["optimised_success"]]
    ratios = np.array([p["optimised_s"] / p["straight_s"] for p in done])
    out = {
        "ratio_n": len(done),
        "mean_ratio": float(ratios.mean()) if len(done) else None,
        "median_ratio": float(np.median(ratios)) if len(done) else None,
        "ratio_ci": None,
        "failed": {p: sum(not q[f"{p}_success"] for q in pairs) for p in COMPARED_POLICIES},
        "failed_pairs": len(pairs) - len(done),
    }
    if len(done) >= MIN_INTERVAL:
        _, low, high = paired_bootstrap(ratios, seed)
        out["ratio_ci"] = [low, high]
    return out


# --- the in-process runner ----------------------------------------------------------------------


def run_sessions(plans: list[SessionPlan], gui: bool = False) -> list[SessionOutcome]:
    """Sessions of one scene, in this process, on one world (reset for each episode)."""
    from sim.world import open_world

    world = open_world(plans[0].scene_seed, plans[0].difficulty, gui=gui)
    try:
        outcomes = []
        for plan in plans:
            scene = world.scene
            episodes = plan.episodes(len(scene.objects))
            assistant = Assistant(
                GoalPredictor(scene.goal_set()),
                arbitration_from_spec(episodes[0].arbitration),
                p_policy(plan.policy, scene),
            )
            results = []
            for spec in episodes:
                assistant.arbitration = arbitration_from_spec(spec.arbitration)
                assistant.script = script_of(spec.trial(), scene.goal_set())
                user = spec.user(scene, world.control_dt)
                demo = run_episode(world, assistant, user, plan.max_time, realtime=gui)
                results.append(result_of(demo, spec.goal, spec.keep_trace))
            assistant.close()
            outcomes.append(SessionOutcome(plan, len(scene.objects), results))
        return outcomes
    finally:
        world.close()


class InProcessRunner:
    """Sessions in worker processes (spawned: each its own physics client), the sessions of
    a scene together on one world; `gui` in this process, in a window, in real time."""

    def __init__(self, workers: int = 2, gui: bool = False):
        self.workers = 1 if gui else workers
        self.gui = gui

    def run(self, plans: list[SessionPlan]) -> Iterator[SessionOutcome]:
        groups: dict[tuple[int, str], list[SessionPlan]] = {}
        for plan in plans:
            groups.setdefault((plan.scene_seed, plan.difficulty), []).append(plan)
        jobs = list(groups.values())
        workers = max(1, min(self.workers, len(jobs)))
        if workers == 1:
            for job in jobs:
                yield from run_sessions(job, self.gui)
            return
        with SPAWN.Pool(workers, ignore_interrupt) as pool:
            for outcomes in pool.imap_unordered(run_sessions, jobs):
                yield from outcomes
