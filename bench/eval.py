"""`assist bench eval`: offline evaluation of a store, and its export, timed and checked.

A store is made the way the goal-learner makes one: for each strategy (direct, axis, over,
around), simulated users whose routes come from hidden cost weights (sim.users.WeightedUser,
as in `assist bench learning`) give DEMOS demonstrations in wall scenes, in PyBullet; each
goes through the goal-learner's own online step (learners/costs/goal_learning.py OnlineLearning:
the rejection rule, the prequential score, the served-predictor choice, the re-fit), and
every DEMOS / VERSIONS demos its params (learned weights and the candidate served) are
stored as a model version linked to the demo they were learned from. Then, timed:

    eval_s       `assist eval` of every user (services/evaluate.py: prequential, every
                 baseline, goal models), in `workers` processes at stride 4
    deterministic  a second evaluation (in one process: the first used `workers`) gives the
                 same eval.json, byte for byte
    export       one user's DEMOS episodes written as a LeRobot v3 dataset and read back
                 (pyarrow); its frames against the ticks the store holds for them

baseline, two of them, so that what batching gives is not credited with what less work or a
second process gives:

    unbatched_s  the same evaluation of the whole store (the same stride, the same workers)
                 with each (demo, predictor) a live GoalPredictor of its own, as the services
                 run it: speedup_batching = unbatched_s / eval_s
    naive_s_estimate  that unbatched evaluation fed every tick, in one process: timed on a
                 few demos spread over the store and scaled by (demo, predictor) ticks (the
                 whole would take half an hour): speedup_total = naive_s_estimate / eval_s

(ratios: this host's speed varies from day to day).

real_clock_replay_max_abs: a session on the real clock through the services (robot, assist,
goal-learner of this run's own), its demo read back from the store and replayed at stride 1:
the largest difference from the beliefs recorded live, tick by tick (the assist service
records each tick's measured dt, `tick_dt`; `real_clock.header_dt_max_abs`: the replay with
the demo's one `dt` instead, as before it was kept).

Per strategy: loglik_gain, the per-demo mean log P(true goal) of the newest version before
each demo minus the default weights' (both along the scene's clear routes), with its
bootstrap 95% interval's low end; accuracy.learned and .default on the same demos; the demos
the rejection rule dropped, and the same gain on them.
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
from learners.base.scene import Scene
from learners.costs.goal_learning import OnlineLearning
from learners.intent.evaluation import paired_bootstrap
from learners.intent.features import DEFAULT_WEIGHTS
from learners.intent.replay import EpisodeReplay
from protocols.messages import GOAL_WEIGHTS, SessionOptions
from services.eval_common import EvalOptions
from services.eval_goal import LEARNED, goal_plan, score_tasks
from services.eval_report import eval_text
from services.evaluate import evaluate
from services.export import export_lerobot
from services.store import Store
from sim.episode import EpisodeSpec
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
    """One simulated user's demos (as the store keeps them from the wire) with the weight the
    rejection rule gave each, and each version's params and metrics with the demo it follows,
    from the goal-learner's own step."""
    strategy, index, config = job
    learning_config = LearningConfig(
        seed=config.seed, max_time=config.max_time, scenes=config.scenes
    )
    user_job = UserJob(strategy, index, False, learning_config)
    rng = np.random.default_rng([config.seed, STRATEGIES.index(strategy), index])
    params = sample_user(strategy, rng)
    true_weights = sample_true_weights(strategy, rng)
    user = f"{strategy}-{index}"
    every = max(1, config.demos // config.versions)
    learning, demos, versions = OnlineLearning(), [], []
    for k in range(config.demos):
        scene, demo = record_episode(user_job, EPISODE_KIND, k, params, true_weights)
        step = learning.step(demo, scene)
        demos.append((wire_demo(demo, scene, user, k), step.weight, step.reason))
        if (k + 1) % every == 0 and len(versions) < config.versions:
            versions.append((k, learning.params(), learning.metrics()))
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
            after = {k: (params, metrics) for k, params, metrics in record["versions"]}
            for k, (demo, weight, reason) in enumerate(record["demos"]):
                row, _ = store.add_demo(demo, weight=weight, reason=reason)
                if k in after:
                    store.save_model(record["user"], GOAL_WEIGHTS, *after[k], learned_from=row)


def _gains(rows: list[dict]) -> np.ndarray:
    """Per demo: log P under the newest version before it minus under the default weights."""
    return np.array(
        [r["scores"][LEARNED]["mean_log_p"] - r["scores"]["default"]["mean_log_p"] for r in rows]
    )


def strategy_figures(body: dict, records: list[dict]) -> dict:
    out = {}
    for strategy in STRATEGIES:
        users = [r["user"] for r in records if r["strategy"] == strategy]
        scored = [
            row for u in users for row in body["users"][u]["episodes"] if LEARNED in row["scores"]
        ]
        rows = [r for r in scored if not r["rejected"]]
        rejected = [r for r in scored if r["rejected"]]
        if not rows:
            continue
        mean, low, _ = paired_bootstrap(_gains(rows), seed=0)
        out[strategy] = {
            "demos": len(rows),
            "loglik_gain": round(mean, 4),
            "loglik_gain_ci_low": round(low, 4),
            "accuracy": {
                name: round(float(np.mean([r["scores"][key]["accuracy"] for r in rows])), 4)
                for name, key in (("learned", LEARNED), ("default", "default"))
            },
            "rejected": {
                "demos": len(rejected),
                "loglik_gain": round(float(_gains(rejected).mean()), 4) if rejected else None,
            },
        }
    return out


REPLAYED = ("default", "straight")  # with the versions: the predictors an evaluation runs
NAIVE_SAMPLE = 4  # demos the every-tick, one-process baseline is timed on


def replayed(row: dict) -> int:
    """How many predictors a scored demo was replayed through (`learned` and `served` are
    other names of some of them)."""
    return sum(1 for name in row["scores"] if name in REPLAYED or name.startswith("v"))


def naive_seconds(store: Store, body: dict, sample: int = NAIVE_SAMPLE) -> tuple[float, float]:
    """The naive baseline: the evaluation unbatched (a live GoalPredictor per (demo,
    predictor)) fed every tick, in this one process, timed on `sample` demos spread evenly
    over the store, and scaled by (predictor, tick) pairs to all of them. Returns (the
    estimate for the whole store, the seconds the sample took)."""
    options = EvalOptions(stride=1)
    tasks = [t for user in body["users"] for t in goal_plan(store, user, options)["tasks"]]
    rows = [row for result in body["users"].values() for row in result["episodes"]]
    picked = [int((k + 0.5) * len(rows) / sample) for k in range(min(sample, len(rows)))]
    here = [tasks[i]._replace(source=(store, tasks[i].source[1])) for i in picked]  # no reader
    started = time.perf_counter()
    score_tasks(here, batched=False)
    elapsed = time.perf_counter() - started
    pairs = [row["ticks"] * replayed(row) for row in rows]
    return elapsed * sum(pairs) / max(1, sum(pairs[i] for i in picked)), elapsed


def log_p_difference(a: dict, b: dict) -> float:
    """The largest difference in a demo's mean log P under a predictor between two goal
    evaluations of one store (accuracy is left out: its credit for an exact tie at the top
    flips on a rounding difference where two goals are equally likely)."""
    return max(
        (
            abs(x["scores"][name]["mean_log_p"] - y["scores"][name]["mean_log_p"])
            for user, result in a["users"].items()
            for x, y in zip(result["episodes"], b["users"][user]["episodes"], strict=True)
            for name in x["scores"]
        ),
        default=0.0,
    )


REAL_CLOCK_S = 3.0  # the real-clock session's episode: 300 inputs at 100 Hz, as a person
STORED_WAIT_S = 20.0  # the demo reaches the goal-learner's store within this


def real_clock_replay(zsession, store_path: str | Path, user: str = "real-clock") -> dict:
    """One episode of a new user on the real clock through the services (the assist service
    feeds the belief each tick's measured dt and records it), its demo read back from the
    goal-learner's store and replayed at stride 1 under the predictor the user was served (a
    new user's: the default weights along straight lines): the largest difference from the
    beliefs recorded live, with the recorded dts and with the demo's one `dt`."""
    from clients.simulated import SimulatedSession

    rng = np.random.default_rng(0)
    options = SessionOptions(seed=1, difficulty="wall", arbitration="aggressive", clock="real")
    session = SimulatedSession(zsession, user, options, max_time=REAL_CLOCK_S)
    session.run([EpisodeSpec(sample_user("over", rng), 0, "aggressive", 1)])
    wired = session.demos[0]
    if wired["model_version"] is not None:
        raise ValueError(
            f"user {user!r} is not new: it was served version {wired['model_version']}"
        )
    demo = stored_demo(store_path, user, wired["demo_id"])
    scene = Scene.from_dict(demo["scene"])
    live = np.asarray(demo["posterior"])
    header = {**demo, "tick_dt": None}
    replayed = {
        name: EpisodeReplay(scene, d).posteriors(DEFAULT_WEIGHTS[None], routes=False)[0]
        for name, d in (("tick_dt", demo), ("header_dt", header))
    }
    tick_dt = np.asarray(demo["tick_dt"])
    return {
        "ticks": demo["ticks"],
        "outcome": demo["outcome"],
        "tick_dt": {
            "min": round(float(tick_dt.min()), 5),
            "mean": round(float(tick_dt.mean()), 5),
            "max": round(float(tick_dt.max()), 5),
        },
        "stored_as_sent": bool(np.array_equal(tick_dt, wired["tick_dt"])),
        "max_abs": float(np.abs(replayed["tick_dt"] - live).max()),
        "header_dt_max_abs": float(np.abs(replayed["header_dt"] - live).max()),
    }


def stored_demo(store_path: str | Path, user: str, demo_id: str) -> dict:
    """A demo as the goal-learner stored it, once it has (TimeoutError after STORED_WAIT_S)."""
    deadline = time.monotonic() + STORED_WAIT_S
    while time.monotonic() < deadline:
        with Store(store_path) as store:
            if store.has_demo(demo_id):
                row = next(
                    d["id"] for d in store.demos(user, columns=False) if d["demo_id"] == demo_id
                )
                return store.demo(row, arrays=True)
        time.sleep(0.2)
    raise TimeoutError(f"demo {demo_id} not in {store_path} after {STORED_WAIT_S:.0f} s")


def real_clock_check(folder: str) -> dict:
    """real_clock_replay on services of this run's own: robot, assist and a goal-learner
    with a store in `folder`."""
    import zenoh

    from clients.session import wait_for_services
    from services.bus import zenoh_config
    from services.registry import SESSION_SERVICES
    from services.supervisor import Supervisor

    db = os.path.join(folder, "real-clock.db")
    supervisor = Supervisor.on_free_ports(
        (*SESSION_SERVICES, "goal-learner"),
        extra={"goal-learner": ["--db", db]},
        log_path=Path(folder) / "services.log",
    )
    with supervisor:
        supervisor.wait_ready()
        with zenoh.open(zenoh_config(connect=supervisor.client_endpoints())) as zsession:
            wait_for_services(zsession, timeout=30.0, names=supervisor.services)
            return real_clock_replay(zsession, db)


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
        started = time.perf_counter()
        unbatched = evaluate(store, None, EvalOptions(), workers=config.workers, batched=False)
        unbatched_s = time.perf_counter() - started
        naive_s, sample_s = naive_seconds(store, body)
        versions = sum(len(store.history(u, GOAL_WEIGHTS)) for u in store.users())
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
    real_clock = real_clock_check(folder)
    rows = [row for result in body["users"].values() for row in result["episodes"]]
    speedup_batching = round(unbatched_s / eval_s, 2)
    speedup_total = round(naive_s / eval_s, 1)
    return {
        "eval_s": round(eval_s, 3),
        "speedup_batching": speedup_batching,
        "speedup_total": speedup_total,
        "real_clock_replay_max_abs": real_clock["max_abs"],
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
        "deterministic": eval_text(body) == eval_text(again),
        "baseline": {
            "stride": EvalOptions().stride,
            "workers": config.workers,
            "predictor_replays": sum(replayed(r) for r in rows),
            "predictor_ticks": sum(r["ticks"] * replayed(r) for r in rows),
            "unbatched_s": round(unbatched_s, 2),
            "unbatched_log_p_max_abs_diff": log_p_difference(body, unbatched),
            "naive_s_estimate": round(naive_s, 1),
            "naive_sample_demos": min(NAIVE_SAMPLE, len(rows)),
            "naive_sample_s": round(sample_s, 2),
            "speedup_batching": speedup_batching,
            "speedup_total": speedup_total,
            "speedup_stride_and_workers": round(naive_s / unbatched_s, 2),
        },
        "real_clock": real_clock,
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
    add_run_flags(parser, defaults.seed, defaults.workers)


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
        f"{'acc default':>12} {'rejected':>9}",
    ]
    for name, row in figures["strategies"].items():
        lines.append(
            f"{name:<8} {row['demos']:>6} {row['loglik_gain']:>8.3f} "
            f"{row['loglik_gain_ci_low']:>8.3f} {row['accuracy']['learned']:>12.3f} "
            f"{row['accuracy']['default']:>12.3f} {row['rejected']['demos']:>9}"
        )
    b = figures["baseline"]
    lines += [
        f"unbatched (a live predictor per (demo, predictor), stride {b['stride']}, "
        f"{b['workers']} workers, the whole store): {b['unbatched_s']:.1f} s, "
        f"batching {b['speedup_batching']:.1f}x (log P differs by at most "
        f"{b['unbatched_log_p_max_abs_diff']:g})",
        f"naive (every tick, one process; from {b['naive_sample_demos']} demos): about "
        f"{b['naive_s_estimate']:.0f} s, {b['speedup_total']:.0f}x in all",
    ]
    r = figures["real_clock"]
    lines.append(
        f"real clock: {r['ticks']} ticks, dt {r['tick_dt']['min'] * 1e3:.1f}-"
        f"{r['tick_dt']['max'] * 1e3:.1f} ms; replay vs live belief max |diff| "
        f"{r['max_abs']:.1e} (with one dt: {r['header_dt_max_abs']:.1e})"
    )
    e = figures["export"]
    lines.append(
        f"export: {e['episodes']} episodes, {e['frames']} frames (store {e['store_ticks']} "
        f"ticks) in {e['seconds']:.2f} s"
    )
    return lines
