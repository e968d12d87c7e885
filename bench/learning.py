"""`assist bench learning`: does a user's next episode get predicted better after each demo?

For each strategy (direct, axis, over, around), seeded simulated users whose routes come from
hidden cost weights drawn around the strategy's (sim.users.WeightedUser), in wall scenes
where the straight way is mostly blocked. Each user gives demonstrations one at a time to the
goal-learner's code path: the rejection rule, constraints against the clear routes, one
re-solve of the max-margin QP, the demo and a model version written to a SQLite store.

Prediction is scored on held-out episodes of the same user in scenes the learner never sees:
accuracy = the fraction of ticks at which the posterior's argmax is the user's goal. Every
column uses the same predictor (eq. 2, cost-to-go along the cheapest clear route,
learners/intent/routes.py) and differs only in weights: `default` (path length), `oracle` (the
user's hidden weights) and `after.K` (learned from the first K demos).

The corrupted run: the same kind of users, with 30% of their demos made under aggressive
assistance that starts out sure of a wrong goal (prior 0.9 on it); the user fights it to
their goal, and the path is bent. The learner learns from those demos once with the
rejection rule (learners/costs/goal_learning.py) and once taking every demo that reached a goal.
The rule is judged by how each demo started (`rejection`) and by its path (`rejection.by_path`:
bent if it lies farther from the user's unassisted path than the user's own second try).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass

import numpy as np

from bench.common import percentiles
from cli.args import integer
from cli.progress import progress_bar
from learners.assist.arbitration import ARBITRATION_MODES
from learners.assist.assistance import Assistant, StraightLineP
from learners.costs.goal_learning import OnlineLearning
from learners.intent.features import DEFAULT_WEIGHTS
from learners.intent.prediction import DEFAULT_BETA, GoalPredictor
from protocols.messages import GOAL_WEIGHTS, SCENE_KINDS
from services.store import Store
from sim.episode import run_episode
from sim.users import STRATEGIES, WeightedUser, sample_true_weights, sample_user
from sim.workers import SPAWN, quiet_on_interrupt
from sim.world import open_world

CHECKPOINTS = (0, 1, 3, 5, 10)
BETA_FACTORS = (0.25, 4.0)  # the oracle again with beta this many times the predictor's
WRONG_PRIOR = 0.9


@dataclass(frozen=True)
class LearningConfig:
    users: int = 5  # per strategy
    demos: int = 10
    held_out: int = 4
    corrupted_fraction: float = 0.3
    seed: int = 0
    workers: int = 2
    max_time: float = 30.0
    scenes: str = "wall"
    keep: str | None = None  # a folder to keep each user's store in (for `assist eval`)


@dataclass(frozen=True)
class UserJob:
    strategy: str
    index: int
    corrupted: bool
    config: LearningConfig


def _episode_seed(job: UserJob, kind: int, k: int) -> int:
    strategy = STRATEGIES.index(job.strategy)
    sequence = np.random.SeedSequence([job.config.seed, strategy, job.index, kind, k])
    return int(sequence.generate_state(1)[0])


def accuracy(
    demo: dict, scene, weights: np.ndarray, beta: float = DEFAULT_BETA, routes: bool = True
) -> float:
    """Fraction of a recorded episode's ticks at which the argmax is the user's goal, with
    cost-to-go along routes past the scene's obstacles (or, `routes` False, straight lines:
    the predictor a user without a model gets)."""
    obstacles = scene.obstacles if routes else None
    predictor = GoalPredictor(scene.goal_set(), weights, beta=beta, obstacles=obstacles)
    twist, right = demo["user_twist"], 0
    for t in range(demo["ticks"]):
        posterior = predictor.update(
            demo["position"][t], demo["orientation"][t], twist[t, :3], twist[t, 3:], demo["dt"]
        )
        right += int(np.argmax(posterior)) == demo["goal"]
    return right / max(1, demo["ticks"])


ASSISTED = ("alone", "wrong", "right")  # how a recorded episode is assisted


def record_episode(
    job: UserJob, kind: int, k: int, params, weights, assisted: str = "alone", retry: int = 0
):
    """One recorded episode of the user: (scene, demo). `assisted` "alone": no assistance;
    "wrong": aggressive assistance that starts out sure of another goal (the robot bends the
    path); "right": aggressive assistance that starts out sure of the user's goal (made with
    the robot leading, which the rejection rule should keep where it leaves the path clean).
    `retry` > 0: the same scene and goal with the user's input noise drawn afresh, the user's
    own second try."""
    if assisted not in ASSISTED:
        raise ValueError(f"assisted is one of {ASSISTED}, got {assisted!r}")
    seed = _episode_seed(job, kind, k)
    rng = np.random.default_rng(seed)
    world = open_world(int(rng.integers(2**31)), job.config.scenes)
    try:
        scene = world.scene
        n = len(scene.objects)
        goal = int(rng.integers(n))
        noise = np.random.default_rng([seed, retry]) if retry else rng
        user = WeightedUser(params, scene, goal, noise, weights, world.control_dt)
        prior, arbitration = None, ARBITRATION_MODES["none"]  # the user alone
        if assisted != "alone":
            sure = goal
            if assisted == "wrong":
                sure = int(rng.choice([g for g in range(n) if g != goal]))
            prior = np.full(n, (1 - WRONG_PRIOR) / (n - 1))
            prior[sure] = WRONG_PRIOR
            arbitration = ARBITRATION_MODES["aggressive"]
        goals = scene.goal_set()
        assistant = Assistant(GoalPredictor(goals, prior=prior), arbitration, StraightLineP(goals))
        demo = run_episode(world, assistant, user, job.config.max_time)
    finally:
        world.close()
    demo["goal"] = goal
    demo["route"] = user.shape
    return scene, demo


def path_deviation(positions: np.ndarray, reference: np.ndarray, points: int = 50) -> float:
    """Mean distance (m) between two hand paths at equal fractions of their length: how far a
    demo's path lies from the user's own, whatever the speeds along them."""

    def resampled(path: np.ndarray) -> np.ndarray:
        path = np.asarray(path, dtype=float)
        length = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(path, axis=0), axis=1))])
        at = np.linspace(0.0, length[-1], points)
        return np.stack([np.interp(at, length, path[:, i]) for i in range(path.shape[1])], 1)

    return float(np.mean(np.linalg.norm(resampled(positions) - resampled(reference), axis=1)))


def path_labels(job: UserJob, demos: list, params, weights) -> tuple[list[float], list[float]]:
    """Each demo's ground truth, by its path rather than by how the robot started: its
    distance from the same user's unassisted episode (same seed: scene, goal, noise), and the
    user's own noise floor, the distance of a second try alone (noise drawn afresh) from the
    first. A demo no farther from the user's path than their own second try is clean."""
    deviation, floor = [], []
    for k, (_, demo) in enumerate(demos):
        alone = record_episode(job, 2, k, params, weights)[1]["position"]
        again = record_episode(job, 2, k, params, weights, retry=1)[1]["position"]
        deviation.append(round(path_deviation(demo["position"], alone), 4))
        floor.append(round(path_deviation(again, alone), 4))
    return deviation, floor


def wire_demo(demo: dict, scene, user: str, episode: int) -> dict:
    """The demo as the store keeps one from the wire."""
    out = {k: demo[k] for k in ("outcome", "at_goal", "ticks", "dt", "arbitration")}
    out.update({k: demo[k].tolist() for k in ("time", "position", "orientation")})
    out.update({k: demo[k].tolist() for k in ("user_twist", "command_twist", "posterior")})
    out.update(
        demo_id=f"{user}-bench-{episode}",
        user=user,
        session="bench",
        episode=episode,
        clock="sim",
        goals=[o.name for o in scene.objects],
        scene=scene.to_dict(),
        model_version=None,
        alpha=demo["alpha"].tolist(),
    )
    for name in ("joints", "aperture"):
        if demo.get(name) is not None:
            out[name] = np.asarray(demo[name]).tolist()
    return out


def _learn(
    job, demos, store: Store | None, reject: bool, timings: dict
) -> tuple[list[np.ndarray], list[str]]:
    """Weights after each demo (index 0: before any) and the predictor served after each,
    from the goal-learner's own step (learners/costs/goal_learning.py: OnlineLearning)."""
    learning = OnlineLearning(reject=reject)
    user = f"{job.strategy}-{job.index}-{'reject' if reject else 'all'}"
    out, served = [DEFAULT_WEIGHTS.copy()], [learning.selection.served]
    for k, (scene, demo) in enumerate(demos):
        started = time.perf_counter()
        step = learning.step(demo, scene)
        if step.weight > 0 and learning.learner.demos_seen > 1:
            timings["update_ms"].append((time.perf_counter() - started) * 1e3)
        timings["kept"].append(step.weight)
        if store is not None:
            started = time.perf_counter()
            row, _ = store.add_demo(
                wire_demo(demo, scene, user, k), weight=step.weight, reason=step.reason
            )
            timings["demo_write_ms"].append((time.perf_counter() - started) * 1e3)
            started = time.perf_counter()
            store.save_model(
                user, GOAL_WEIGHTS, learning.params(), learning.metrics(), learned_from=row
            )
            timings["model_write_ms"].append((time.perf_counter() - started) * 1e3)
        out.append(step.weights)
        served.append(step.served)
    return out, served


def run_user(job: UserJob) -> dict:
    """Everything one simulated user contributes to the benchmark."""
    config = job.config
    rng = np.random.default_rng(_episode_seed(job, 0, 0))
    params = sample_user(job.strategy, rng)
    true_weights = sample_true_weights(job.strategy, rng)
    held_out = [record_episode(job, 1, k, params, true_weights) for k in range(config.held_out)]
    n_bent = round(config.corrupted_fraction * config.demos) if job.corrupted else 0
    bent = set(rng.choice(config.demos, size=n_bent, replace=False).tolist())
    # the corrupted run's demos are all assisted: bent ones sure of a wrong goal, the others
    # of the user's own (the clean run's users are alone)
    clean = "right" if job.corrupted else "alone"
    demos = [
        record_episode(job, 2, k, params, true_weights, "wrong" if k in bent else clean)
        for k in range(config.demos)
    ]
    timings = {k: [] for k in ("update_ms", "demo_write_ms", "model_write_ms", "kept")}

    def score(weights: np.ndarray, beta: float = DEFAULT_BETA, routes: bool = True) -> float:
        return float(np.mean([accuracy(d, s, weights, beta, routes) for s, d in held_out]))

    out = {
        "strategy": job.strategy,
        "corrupted": job.corrupted,
        "true_weights": true_weights.tolist(),
        "routes": [d["route"] for _, d in demos],
        "reached": float(np.mean([d["at_goal"] == d["goal"] for _, d in held_out + demos])),
        "default": score(DEFAULT_WEIGHTS),
        "default_straight": score(DEFAULT_WEIGHTS, routes=False),
        "oracle": score(true_weights),
    }
    name = f"{job.strategy}-{job.index}-{'corrupted' if job.corrupted else 'clean'}.db"
    with (
        tempfile.TemporaryDirectory() as folder,
        Store(os.path.join(config.keep or folder, name)) as store,
    ):
        if job.corrupted:
            kept = _learn(job, demos, store, True, timings)[0][-1]
            taken = _learn(job, demos, None, False, {k: [] for k in timings})[0][-1]
            out["with_rejection"] = score(kept)
            out["without_rejection"] = score(taken)
            out["bent"] = sorted(bent)
            out["kept"] = timings["kept"]
            out["at_a_goal"] = [d["at_goal"] is not None for _, d in demos]
            out["deviation_m"], out["noise_floor_m"] = path_labels(job, demos, params, true_weights)
        else:
            curve, served = _learn(job, demos, store, True, timings)
            out["after"] = {str(k): score(curve[k]) for k in CHECKPOINTS if k <= config.demos}
            held = {  # what each candidate predicts on the held-out episodes after k demos
                "default_straight": out["default_straight"],
                "default_routes": out["default"],
            }
            out["selected"] = {
                str(k): held[served[k]] if served[k] in held else out["after"][str(k)]
                for k in CHECKPOINTS
                if k <= config.demos
            }
            out["served"] = served
            out["learned_weights"] = curve[-1].tolist()
            out["oracle_beta"] = {
                str(f): score(true_weights, f * DEFAULT_BETA) for f in BETA_FACTORS
            }
    out["timings"] = timings
    return out


def _p(samples: list[float], q: float) -> float | None:
    """A percentile rounded for the report; None where nothing was measured."""
    return round(percentiles(samples, q)[0], 2) if samples else None


def _mean(rows: list[dict], key) -> float:
    return round(float(np.mean([key(r) for r in rows])), 3)


def summarize(results: list[dict]) -> dict:
    clean = [r for r in results if not r["corrupted"]]
    corrupted = [r for r in results if r["corrupted"]]
    strategies = {}
    for strategy in STRATEGIES:
        rows = [r for r in clean if r["strategy"] == strategy]
        if not rows:
            continue
        strategies[strategy] = {
            "users": len(rows),
            "default": _mean(rows, lambda r: r["default"]),
            "default_straight": _mean(rows, lambda r: r["default_straight"]),
            "oracle": _mean(rows, lambda r: r["oracle"]),
            "after": {k: _mean(rows, lambda r, k=k: r["after"][k]) for k in rows[0]["after"]},
            # the accuracy of what is served after k demos (learners/costs/selection.py)
            "selected": {
                "after": {
                    k: _mean(rows, lambda r, k=k: r["selected"][k]) for k in rows[0]["selected"]
                }
            },
            "reached": _mean(rows, lambda r: r["reached"]),
            "oracle_beta_x": {
                f: _mean(rows, lambda r, f=f: r["oracle_beta"][f]) for f in rows[0]["oracle_beta"]
            },
        }
    updates = [v for r in results for v in r["timings"]["update_ms"]]
    demo_writes = [v for r in results for v in r["timings"]["demo_write_ms"]]
    model_writes = [v for r in results for v in r["timings"]["model_write_ms"]]
    figures = {
        "strategies": strategies,
        "update_ms_p50": _p(updates, 50),
        "update_ms_p99": _p(updates, 99),
        "store_write_ms_p50": _p(model_writes, 50),
        "demo_write_ms_p50": _p(demo_writes, 50),
    }
    if corrupted:
        figures["corrupted"] = {
            "users": len(corrupted),
            "with_rejection": _mean(corrupted, lambda r: r["with_rejection"]),
            "without_rejection": _mean(corrupted, lambda r: r["without_rejection"]),
            "oracle": _mean(corrupted, lambda r: r["oracle"]),
            "default": _mean(corrupted, lambda r: r["default"]),
            "bent_dropped": _mean(
                corrupted, lambda r: np.mean([r["kept"][k] == 0 for k in r["bent"]])
            ),
            "clean_dropped": _mean(
                corrupted,
                lambda r: np.mean(
                    [r["kept"][k] == 0 for k in range(len(r["kept"])) if k not in r["bent"]]
                ),
            ),
        }
        figures["rejection"] = rejection_rates(corrupted)
    return figures


def rejection_rates(corrupted: list[dict]) -> dict:
    """The rejection rule judged both ways, over every corrupted-run demo that reached a goal
    (one that reached none teaches nothing, whatever the rule): the share of clean demos it
    drops, and of bent ones; and the shares it halves. Top level, as the issue defines them:
    clean = aggressive assistance sure of the user's goal, bent = sure of another. `by_path`:
    by each demo's ground truth, clean = its path no farther from the user's unassisted one
    than the user's own second try (`path_labels`)."""

    def rates(is_bent) -> dict:
        clean, bent = [], []
        for r in corrupted:
            for k, weight in enumerate(r["kept"]):
                if r["at_a_goal"][k]:
                    (bent if is_bent(r, k) else clean).append(weight)
        clean, bent = np.array(clean), np.array(bent)

        def share(values: np.ndarray, weight: float) -> float | None:
            return round(float(np.mean(values == weight)), 3) if len(values) else None

        return {
            "false_positive_rate": share(clean, 0.0),
            "true_positive_rate": share(bent, 0.0),
            "clean_halved": share(clean, 0.5),
            "bent_halved": share(bent, 0.5),
            "clean_demos": len(clean),
            "bent_demos": len(bent),
        }

    out = rates(lambda r, k: k in r["bent"])
    if all("deviation_m" in r for r in corrupted):
        out["by_path"] = rates(lambda r, k: r["deviation_m"][k] > r["noise_floor_m"][k])
    return out


def run(config: LearningConfig = LearningConfig(), progress=None) -> tuple[dict, list[dict]]:
    """The figures, and every user's own results (for the plot)."""
    jobs = [
        UserJob(strategy, index, corrupted, config)
        for corrupted in (False, True)
        for strategy in STRATEGIES
        for index in range(config.users)
    ]
    results = []
    with ProcessPoolExecutor(
        max_workers=config.workers, mp_context=SPAWN, initializer=quiet_on_interrupt
    ) as pool:
        for result in pool.map(run_user, jobs):
            results.append(result)
            if progress is not None:
                progress.update(1)
    figures = summarize(results)
    figures["config"] = {
        "users_per_strategy": config.users,
        "demos": config.demos,
        "held_out": config.held_out,
        "corrupted_fraction": config.corrupted_fraction,
        "seed": config.seed,
        "scenes": config.scenes,
    }
    return figures, results


def plot(figures: dict, path: str) -> None:
    """Learning curves per strategy against the default and oracle weights."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    strategies = figures["strategies"]
    fig, axes = plt.subplots(1, len(strategies), figsize=(4 * len(strategies), 3.6), sharey=True)
    for ax, (name, row) in zip(np.atleast_1d(axes), strategies.items(), strict=True):
        demos = [int(k) for k in row["after"]]
        ax.plot(demos, list(row["after"].values()), "o-", label="learned")
        served = row["selected"]["after"]
        ax.plot([int(k) for k in served], list(served.values()), "s--", label="served")
        ax.axhline(row["oracle"], color="tab:green", ls="--", label="oracle (true weights)")
        ax.axhline(row["default"], color="tab:red", ls=":", label="default (path length)")
        ax.axhline(
            row["default_straight"], color="0.5", ls="-.", lw=1, label="default, straight lines"
        )
        ax.set_title(name)
        ax.set_xlabel("demonstrations")
        ax.set_ylim(0, 1)
        ax.grid(alpha=0.3)
    np.atleast_1d(axes)[0].set_ylabel("held-out accuracy (argmax = goal)")
    np.atleast_1d(axes)[0].legend(loc="lower right", fontsize=8)
    fig.suptitle("Online max-margin learning of each user's cost weights")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    defaults = LearningConfig()
    parser.add_argument(
        "--users", type=integer(1), default=defaults.users, help="users per strategy (5)"
    )
    parser.add_argument(
        "--demos", type=integer(1), default=defaults.demos, help="demos per user (10)"
    )
    parser.add_argument(
        "--held-out",
        type=integer(1),
        default=defaults.held_out,
        help="held-out episodes per user (4)",
    )
    parser.add_argument(
        "--scenes", default=defaults.scenes, choices=SCENE_KINDS, help="scenes (wall)"
    )
    parser.add_argument(
        "--seed", type=integer(0), default=defaults.seed, help="seed of the users (0)"
    )
    parser.add_argument(
        "--workers", type=integer(1), default=defaults.workers, help="processes, one user each (2)"
    )
    parser.add_argument(
        "--plot",
        default="learning.png",
        help="PNG of the learning curves (learning.png); '' for none",
    )
    parser.add_argument(
        "--keep",
        help="keep each user's store in this folder (STRATEGY-I-clean.db, ...) for `assist "
        "eval` (default: temporary)",
    )


def main(options: argparse.Namespace) -> dict:
    config = LearningConfig(
        users=options.users,
        demos=options.demos,
        held_out=options.held_out,
        seed=options.seed,
        workers=options.workers,
        scenes=options.scenes,
        keep=options.keep,
    )
    if config.keep:
        os.makedirs(config.keep, exist_ok=True)
    users = 2 * len(STRATEGIES) * config.users
    where = f"kept in {config.keep}" if config.keep else "removed after (--keep DIR keeps them)"
    print(
        "assist bench learning: each simulated user's demos and models go to a store of its "
        f"own, {where}",
        file=sys.stderr,
    )
    with progress_bar(users, options.json, "user", "learning") as bar:
        figures, _ = run(config, progress=bar)
    if options.plot:
        plot(figures, options.plot)
        figures["plot"] = options.plot
    return figures


def report(figures: dict) -> list[str]:
    """The learning curves as a table, then the timings and the corrupted run."""
    checkpoints = next(iter(figures["strategies"].values()))["after"]
    lines = [
        f"{'strategy':<8} {'default':>8} {'oracle':>8} "
        + " ".join(f"{'after ' + k:>8}" for k in checkpoints)
    ]
    for name, row in figures["strategies"].items():
        after = " ".join(f"{v:>8.3f}" for v in row["after"].values())
        lines.append(f"{name:<8} {row['default']:>8.3f} {row['oracle']:>8.3f} {after}")
        served = " ".join(f"{v:>8.3f}" for v in row["selected"]["after"].values())
        lines.append(f"{'  served':<8} {'':>8} {'':>8} {served}")
    for key in ("update_ms_p50", "store_write_ms_p50", "demo_write_ms_p50"):
        lines.append(f"{key:<24} {figures[key]}")
    if "corrupted" in figures:
        lines.append(f"corrupted {json.dumps(figures['corrupted'])}")
        lines.append(f"rejection {json.dumps(figures['rejection'])}")
    if "plot" in figures:
        lines.append(f"plot: {figures['plot']}")
    return lines
