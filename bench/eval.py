"""`assist bench eval`: offline evaluation of a store, and its export, timed and checked.

A store is made the way the goal-learner makes one: for each strategy (direct, axis, over,
around), simulated users whose routes come from hidden cost weights (sim.users.WeightedUser,
as in `assist bench learning`) give DEMOS demonstrations in wall scenes, in PyBullet; the
learner takes each one it keeps (the rejection rule, one max-margin re-fit), and every
DEMOS / VERSIONS demos its weights are stored as a model version linked to the demo they
were learned from. Then, timed:

    eval_s       `assist eval` of every user (services/evaluate.py: prequential, every
                 baseline, goal models), in this process
    deterministic  a second evaluation (in one process: the first used `workers`) gives the
                 same eval.json, byte for byte
    export       one user's DEMOS episodes written as a LeRobot v3 dataset and read back
                 (pyarrow); its frames against the ticks the store holds for them

baseline: what the same evaluation would take with the live GoalPredictor fed every tick, one
per (demo, predictor), timed on a few demos here and now and scaled to all of them; and
eval_s's speedup over it (a ratio: this host's speed varies from day to day).

Per strategy: loglik_gain, the per-demo mean log P(true goal) of the newest version before
each demo minus the default weights' (both along the scene's clear routes), with its
bootstrap 95% interval's low end; accuracy.learned and .default on the same demos.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from bench.common import add_run_flags, run_jobs
from bench.learning import LearningConfig, UserJob, record_episode, wire_demo
from cli.args import integer
from cli.progress import progress_bar
from learners.evaluation import paired_bootstrap
from learners.features import DEFAULT_WEIGHTS, FEATURE_NAMES
from learners.goal_learning import add_demo, demo_weight, learned_weights, new_learner
from learners.prediction import GoalPredictor
from learners.scene import Scene
from protocols.messages import GOAL_WEIGHTS
from services.eval_report import eval_text
from services.evaluate import LEARNED, EvalOptions, evaluate
from services.export import export_lerobot
from services.store import Store
from sim.users import STRATEGIES, sample_true_weights, sample_user

EPISODE_KIND = 3  # bench.learning's seeds: 1 held out, 2 demos; these users' demos are 3


@dataclass(frozen=True)
class EvalBenchConfig:
    users: int = 1  # per strategy
    demos: int = 100  # per user
    versions: int = 10  # per user
    seed: int = 0
    workers: int = 2
    max_time: float = 30.0
    scenes: str = "wall"


def user_record(job: tuple[str, int, EvalBenchConfig]) -> dict:
    """One simulated user's demos (as the store keeps them from the wire), the weight the
    rejection rule gave each, and the weights of each version with the demo it follows."""
    strategy, index, config = job
    learning = LearningConfig(seed=config.seed, max_time=config.max_time, scenes=config.scenes)
    user_job = UserJob(strategy, index, False, learning)
    rng = np.random.default_rng([config.seed, STRATEGIES.index(strategy), index])
    params = sample_user(strategy, rng)
    true_weights = sample_true_weights(strategy, rng)
    user = f"{strategy}-{index}"
    every = max(1, config.demos // config.versions)
    learner, demos, versions = new_learner(), [], []
    for k in range(config.demos):
        scene, demo = record_episode(user_job, EPISODE_KIND, k, params, true_weights)
        weight, reason = demo_weight(
            demo["outcome"], demo["at_goal"], demo["posterior"], demo["alpha"]
        )
        if weight > 0:
            goal = scene.goal_set().goals[demo["at_goal"]]
            add_demo(learner, goal, scene.obstacles, demo["position"], demo["orientation"], weight)
            learner.fit()
        demos.append((wire_demo(demo, scene, user, k), weight, reason))
        if (k + 1) % every == 0 and len(versions) < config.versions:
            versions.append((k, learned_weights(learner).tolist(), learner.demos_seen))
    return {
        "user": user,
        "strategy": strategy,
        "true_weights": true_weights.tolist(),
        "demos": demos,
        "versions": versions,
    }


def write_store(path: str, records: list[dict]) -> None:
    """The users' demos and versions into a store, in the order the learner made them."""
    with Store(path, writer=True) as store:
        for record in records:
            after = {k: (w, n) for k, w, n in record["versions"]}
            for k, (demo, weight, reason) in enumerate(record["demos"]):
                row, _ = store.add_demo(demo, weight=weight, reason=reason)
                if k in after:
                    weights, seen = after[k]
                    store.save_model(
                        record["user"],
                        GOAL_WEIGHTS,
                        {"weights": weights, "features": list(FEATURE_NAMES), "served": "learned"},
                        {"demos": seen},
                        learned_from=row,
                    )


def strategy_figures(body: dict, records: list[dict]) -> dict:
    out = {}
    for strategy in STRATEGIES:
        users = [r["user"] for r in records if r["strategy"] == strategy]
        rows = [
            row
            for u in users
            for row in body["users"][u]["episodes"]
            if not row["rejected"] and LEARNED in row["scores"]
        ]
        if not rows:
            continue
        gain = np.array(
            [
                r["scores"][LEARNED]["mean_log_p"] - r["scores"]["default"]["mean_log_p"]
                for r in rows
            ]
        )
        mean, low, _ = paired_bootstrap(gain, seed=0)
        out[strategy] = {
            "demos": len(rows),
            "loglik_gain": round(mean, 4),
            "loglik_gain_ci_low": round(low, 4),
            "accuracy": {
                "learned": round(
                    float(np.mean([r["scores"][LEARNED]["accuracy"] for r in rows])), 4
                ),
                "default": round(
                    float(np.mean([r["scores"]["default"]["accuracy"] for r in rows])), 4
                ),
            },
        }
    return out


REPLAYED = ("default", "straight")  # with the versions: the predictors a naive replay runs


def naive_seconds(store: Store, body: dict, sample: int = 1) -> tuple[float, int]:
    """The baseline, side by side: what the same evaluation would take with a GoalPredictor
    per (demo, predictor) fed every tick (the live predictor, as the services run it), from
    timing it on `sample` demos; and the (demo, predictor) pairs it would replay."""
    user, result = list(body["users"].items())[-1]
    weights = {
        f"v{m['version']}": m["params"]["weights"] for m in store.history(user, GOAL_WEIGHTS)
    }
    weights.update(default=DEFAULT_WEIGHTS.tolist(), straight=DEFAULT_WEIGHTS.tolist())
    ticks, started = 0, time.perf_counter()
    for row in result["episodes"][-sample:]:
        demo = store.demo(row["demo"], arrays=True)
        scene = Scene.from_dict(demo["scene"])
        for name in row["scores"]:
            if name not in weights:
                continue
            obstacles = None if name == "straight" else scene.obstacles
            predictor = GoalPredictor(
                scene.goal_set(), np.array(weights[name]), obstacles=obstacles
            )
            twist = demo["user_twist"]
            for t in range(demo["ticks"]):
                predictor.update(
                    demo["position"][t],
                    demo["orientation"][t],
                    twist[t, :3],
                    twist[t, 3:],
                    demo["dt"],
                )
            ticks += demo["ticks"]
    per_tick = (time.perf_counter() - started) / max(1, ticks)
    pairs, total = 0, 0
    for result in body["users"].values():
        for row in result["episodes"]:
            replayed = [n for n in row["scores"] if n in REPLAYED or n.startswith("v")]
            pairs += len(replayed)
            total += len(replayed) * row["ticks"]
    return per_tick * total, pairs


def run(config: EvalBenchConfig, folder: str, progress=None) -> dict:
    jobs = [(s, i, config) for s in STRATEGIES for i in range(config.users)]
    records = run_jobs(user_record, jobs, config.workers, progress)
    path = os.path.join(folder, "bench.db")
    write_store(path, records)
    with Store(path) as store:
        started = time.perf_counter()
        body = evaluate(store, None, EvalOptions(), workers=config.workers)
        eval_s = time.perf_counter() - started
        again = evaluate(store, None, EvalOptions(), workers=1)
        versions = sum(len(store.history(u, GOAL_WEIGHTS)) for u in store.users())
        naive_s, pairs = naive_seconds(store, body)
        demos = sum(len(r["demos"]) for r in records)
        exported_user = records[0]["user"]  # one user's DEMOS episodes
        started = time.perf_counter()
        exported = export_lerobot(store, Path(folder) / "dataset", exported_user)
    import pyarrow.parquet as pq

    data = pq.read_table(os.path.join(folder, "dataset", "data", "chunk-000", "file-000.parquet"))
    episodes = pq.read_table(
        os.path.join(folder, "dataset", "meta", "episodes", "chunk-000", "file-000.parquet")
    )
    export_s = time.perf_counter() - started
    text = eval_text(body)
    return {
        "eval_s": round(eval_s, 3),
        "versions": versions,
        "demos": demos,
        "strategies": strategy_figures(body, records),
        "export": {
            "episodes": episodes.num_rows,
            "frames": data.num_rows,
            "store_ticks": sum(d["ticks"] for d, _, _ in records[0]["demos"]),
            "seconds": round(export_s, 3),
            "written": exported.episodes,
        },
        "deterministic": text == eval_text(again),
        "baseline": {
            "naive_s_estimate": round(naive_s, 1),
            "predictor_replays": pairs,
            "speedup": round(naive_s / eval_s, 1),
        },
        "config": asdict(config),
    }


def add_arguments(parser: argparse.ArgumentParser) -> None:
    defaults = EvalBenchConfig()
    parser.add_argument(
        "--users", type=integer(1), default=defaults.users, help="users per strategy (1)"
    )
    parser.add_argument(
        "--demos", type=integer(2), default=defaults.demos, help="demos per user (100)"
    )
    parser.add_argument(
        "--versions", type=integer(1), default=defaults.versions, help="versions per user (10)"
    )
    parser.add_argument("--keep", help="keep the store here (a .db path) for `assist eval`")
    add_run_flags(parser, defaults.seed, defaults.workers, "", "nothing")


def main(options: argparse.Namespace) -> dict:
    config = EvalBenchConfig(
        users=options.users,
        demos=options.demos,
        versions=options.versions,
        seed=options.seed,
        workers=options.workers,
    )
    users = config.users * len(STRATEGIES)
    with tempfile.TemporaryDirectory() as folder:
        with progress_bar(users, options.json or options.no_progress, "user", "eval") as bar:
            figures = run(config, folder, bar)
        if options.keep:
            import shutil

            shutil.copyfile(os.path.join(folder, "bench.db"), options.keep)
            figures["store"] = options.keep
    return figures


def report(figures: dict) -> list[str]:
    lines = [
        f"eval of {figures['versions']} versions x {figures['demos']} demos: "
        f"{figures['eval_s']:.2f} s (deterministic: {figures['deterministic']})",
        f"{'strategy':<8} {'demos':>6} {'gain':>8} {'ci low':>8} {'acc learned':>12} "
        f"{'acc default':>12}",
    ]
    for name, row in figures["strategies"].items():
        lines.append(
            f"{name:<8} {row['demos']:>6} {row['loglik_gain']:>8.3f} "
            f"{row['loglik_gain_ci_low']:>8.3f} {row['accuracy']['learned']:>12.3f} "
            f"{row['accuracy']['default']:>12.3f}"
        )
    b = figures["baseline"]
    lines.append(
        f"the live predictor fed every tick, one per (demo, predictor) ({b['predictor_replays']}): "
        f"about {b['naive_s_estimate']:.0f} s, {b['speedup']:.0f}x eval_s"
    )
    e = figures["export"]
    lines.append(
        f"export: {e['episodes']} episodes, {e['frames']} frames (store {e['store_ticks']} "
        f"ticks) in {e['seconds']:.2f} s"
    )
    return lines
