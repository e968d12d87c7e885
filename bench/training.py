"""`assist bench training`: does the robot's feedback teach users to move clearly, faster than
the outcome alone, and is it the feedback's content that does it?

Simulated learning users (sim/learning_users.py: one axis at a time or a detour, an
adaptability from stubborn to quick), each in a scene of their own (easy, 3-6 objects),
assisted (timid, straight-line P, default weights: the robot does not learn here, so t_c
under the live predictor is the reference t_c and only the user changes). Every user plays:

    pre-test   PRETEST episodes (goals drawn), no learning: their starting t_c, t_c0
    training   EPISODES episodes (goals drawn), learning after each one, in one of three arms:
               with feedback (the report of learners/training/coaching.py, as the goal-learner sends
               it), wrong coaching (that report with its tip and attribution drawn at random,
               `scrambled`) or without (only the episode's outcome)
    post-test  the pre-test's goals again (new noise), no learning

in every arm, with the same goals and seeds and the same learning rule (a paired design: the
arms differ only in what the user is shown). t_c is learners/training/transparency.py's:
the fraction of the motion before the prediction was right for good.

episodes_to_halve_tc: the first training episode after which the mean t_c of the last three is
at most t_c0 / 2 (EPISODES + 1 if never: censored, counted), for users whose t_c0 is at least
MIN_TC0 (a user read early from the start has nothing to halve). The ratio of the medians,
without over with, with a bootstrap 95% interval over users. Stubborn users (adaptability 0)
run the same loop, reports and all, with steps of size 0: the change of mean t_c from pre- to
post-test per arm, and the changes they chose to try. post_tc_gain_over: how much lower the
learning users' post-test t_c is with feedback than with wrong coaching and than without
(paired, a bootstrap 95% interval over users). final_time_s: the post-test's mean
completion time of the learning users, per arm. The style curves are how much of the habit is
left (sim/learning_users.py, `habit_left`).
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from dataclasses import dataclass

import numpy as np

from bench.common import add_run_flags, run_jobs
from cli.args import integer
from cli.progress import progress_bar
from learners.assist.arbitration import ARBITRATION_MODES
from learners.assist.assistance import Assistant, StraightLineP
from learners.costs.goal_learning import predictor_for
from learners.intent.features import DEFAULT_WEIGHTS
from learners.training.coaching import episode_feedback
from protocols.messages import MOTIONS, TIP_KINDS
from sim.episode import run_episode
from sim.learning_users import STARTS, sample_learning_user
from sim.world import open_world

ARMS = ("with", "wrong_coaching", "without")
ARM_LABELS = {"with": "with feedback", "wrong_coaching": "wrong coaching", "without": "without"}
MIN_TC0 = 0.15
WINDOW = 3
BOOTSTRAP = 2000


@dataclass(frozen=True)
class TrainingConfig:
    users: int = 30  # learning users (half start axis-by-axis, half with a detour)
    stubborn: int = 6
    episodes: int = 12
    pretest: int = 4
    seed: int = 0
    workers: int = 2
    max_time: float = 30.0
    arbitration: str = "timid"


@dataclass(frozen=True)
class UserJob:
    index: int
    start: str
    adaptability: float
    config: TrainingConfig


def jobs(config: TrainingConfig) -> list[UserJob]:
    """The users: learning ones with adaptability uniform in [0.25, 1], then stubborn ones."""
    rng = np.random.default_rng([config.seed, 1])
    out = [
        UserJob(i, STARTS[i % 2], float(rng.uniform(0.25, 1.0)), config)
        for i in range(config.users)
    ]
    out += [UserJob(config.users + i, STARTS[i % 2], 0.0, config) for i in range(config.stubborn)]
    return out


def _straight_distance(scene, goal: int) -> float:
    grasps = scene.goal_set().goals[goal].grasps
    return float(min(np.linalg.norm(g.position - scene.start_position) for g in grasps))


def scrambled(report: dict, rng: np.random.Generator) -> dict:
    """The wrong-coaching control: `report` with what the simulated user reads of it, the tip's
    kind and the attribution's motion, drawn uniformly from all a report can say (TIP_KINDS,
    MOTIONS), so that the user is told as often as any report can tell, but not what misled
    the robot."""
    return {
        **report,
        "tip_kind": TIP_KINDS[int(rng.integers(len(TIP_KINDS)))],
        "attribution": {
            **(report["attribution"] or {}),
            "motion": MOTIONS[int(rng.integers(len(MOTIONS)))],
        },
    }


def shown(arm: str, report: dict, coach: np.random.Generator) -> dict | None:
    """What a user in `arm` is shown of an episode's report (`coach` draws the wrong one)."""
    if arm == "with":
        return report
    if arm == "wrong_coaching":
        return scrambled(report, coach)
    return None


def run_user(job: UserJob) -> dict:
    """One user's pre-test, and training and post-test in every arm."""
    config = job.config
    seeds = np.random.SeedSequence([config.seed, 2, job.index])
    scene_seed, user_seed, plan_seed = (int(s) for s in seeds.generate_state(3))
    world = open_world(scene_seed % 2**31, "easy")
    scene, dt = world.scene, world.control_dt
    goals = scene.goal_set()
    predictor = predictor_for(scene, DEFAULT_WEIGHTS, learned=False)
    plan = np.random.default_rng(plan_seed)
    pretest_goals = [int(g) for g in plan.integers(len(scene.objects), size=config.pretest)]
    training_goals = [int(g) for g in plan.integers(len(scene.objects), size=config.episodes)]
    noise_seeds = [int(s) for s in plan.integers(2**31, size=2 * config.pretest + config.episodes)]
    arbitration = ARBITRATION_MODES[config.arbitration]

    def play(user, goal: int, noise_seed: int, on_trial: bool) -> tuple[dict, dict]:
        person = user.episode(scene, goal, noise_seed, dt, on_trial)
        assistant = Assistant(
            predictor_for(scene, DEFAULT_WEIGHTS, False), arbitration, StraightLineP(goals)
        )
        demo = run_episode(world, assistant, person, config.max_time)
        report = episode_feedback(demo, goal, predictor, predictor, [], scene.obstacles)
        return demo, report

    def block(user, goals_, seeds_) -> tuple[list[float], list[float]]:
        tc, times = [], []
        for goal, noise_seed in zip(goals_, seeds_, strict=True):
            demo, report = play(user, goal, noise_seed, on_trial=False)
            tc.append(report["reference"]["settled_at"])
            times.append(demo["ticks"] * dt)
        return tc, times

    try:
        pretest = block(
            sample_learning_user(job.start, job.adaptability, np.random.default_rng(user_seed)),
            pretest_goals,
            noise_seeds[: config.pretest],
        )
        arms = {}
        for arm in ARMS:
            user = sample_learning_user(
                job.start, job.adaptability, np.random.default_rng(user_seed)
            )
            coach = np.random.default_rng([config.seed, 3, job.index])
            tc, times, styles = [], [], []
            train_seeds = noise_seeds[config.pretest : config.pretest + config.episodes]
            for goal, noise_seed in zip(training_goals, train_seeds, strict=True):
                demo, report = play(user, goal, noise_seed, on_trial=True)
                tc.append(report["reference"]["settled_at"])
                times.append(demo["ticks"] * dt)
                user.learn(times[-1], _straight_distance(scene, goal), shown(arm, report, coach))
                styles.append(user.habit_left)
            post = block(user, pretest_goals, noise_seeds[config.pretest + config.episodes :])
            arms[arm] = {
                "tc": tc,
                "times": times,
                "styles": styles,
                "trials": user.trials,
                "post_tc": post[0],
                "post_times": post[1],
            }
    finally:
        world.close()
    return {
        "index": job.index,
        "start": job.start,
        "adaptability": job.adaptability,
        "tc0": float(np.mean(pretest[0])),
        "pre_times": pretest[1],
        "arms": arms,
    }


def episodes_to_halve(tc: list[float], tc0: float) -> int:
    """The first episode (1-based) after which the mean of the last WINDOW t_c is at most
    tc0 / 2; len(tc) + 1 if none is."""
    for k in range(WINDOW, len(tc) + 1):
        if np.mean(tc[k - WINDOW : k]) <= tc0 / 2:
            return k
    return len(tc) + 1


def _ratio_ci(without: np.ndarray, with_: np.ndarray, seed: int) -> float:
    """The 2.5th percentile of the ratio of medians, users resampled in pairs."""
    rng = np.random.default_rng(seed)
    n = len(without)
    picks = rng.integers(n, size=(BOOTSTRAP, n))
    ratios = np.median(without[picks], axis=1) / np.median(with_[picks], axis=1)
    return float(np.percentile(ratios, 2.5))


def _paired_gain(other: np.ndarray, with_: np.ndarray, seed: int) -> dict:
    """How much lower the post-test t_c is with feedback than in another arm (the mean over
    users of other - with), with a bootstrap 95% interval, users resampled in pairs."""
    gains = other - with_
    if len(gains) == 0:
        return {"mean": None, "ci95": None}
    rng = np.random.default_rng(seed)
    means = gains[rng.integers(len(gains), size=(BOOTSTRAP, len(gains)))].mean(axis=1)
    return {
        "mean": float(gains.mean()),
        "ci95": [float(q) for q in np.percentile(means, [2.5, 97.5])],
    }


def summarize(results: list[dict], config: TrainingConfig) -> dict:
    learning = [r for r in results if r["adaptability"] > 0]
    stubborn = [r for r in results if r["adaptability"] == 0]
    measured = [r for r in learning if r["tc0"] >= MIN_TC0]
    halve = {
        arm: np.array([episodes_to_halve(r["arms"][arm]["tc"], r["tc0"]) for r in measured])
        for arm in ARMS
    }
    medians = {arm: float(np.median(halve[arm])) if len(measured) else None for arm in ARMS}
    ratio = medians["without"] / medians["with"] if len(measured) and medians["with"] else None

    post = {arm: np.array([np.mean(r["arms"][arm]["post_tc"]) for r in learning]) for arm in ARMS}

    def change(rows, arm):
        return (
            float(np.mean([np.mean(r["arms"][arm]["post_tc"]) - r["tc0"] for r in rows]))
            if rows
            else None
        )

    def curve(rows, arm):
        return [
            float(np.median([r["arms"][arm]["tc"][k] for r in rows]))
            for k in range(config.episodes)
        ]

    return {
        "episodes_to_halve_tc": {arm: medians[arm] for arm in ARMS},
        "ratio": ratio,
        "ratio_ci_low": _ratio_ci(halve["without"], halve["with"], config.seed)
        if len(measured)
        else None,
        "censored": {arm: int(np.sum(halve[arm] > config.episodes)) for arm in ARMS},
        "users_measured": len(measured),
        "tc0_median": float(np.median([r["tc0"] for r in learning])) if learning else None,
        "post_tc": {arm: float(np.mean(post[arm])) if learning else None for arm in ARMS},
        "post_tc_gain_over": {
            arm: _paired_gain(post[arm], post["with"], config.seed) for arm in ARMS if arm != "with"
        },
        "stubborn": {
            "users": len(stubborn),
            "tc_change": {arm: change(stubborn, arm) for arm in ARMS},
            "changes_tried": {arm: sum(r["arms"][arm]["trials"] for r in stubborn) for arm in ARMS},
        },
        "final_time_s": {
            arm: float(np.mean([np.mean(r["arms"][arm]["post_times"]) for r in learning]))
            for arm in ARMS
        },
        "pre_time_s": float(np.mean([np.mean(r["pre_times"]) for r in learning])),
        "curves": {
            "tc": {arm: curve(measured, arm) for arm in ARMS},
            "style": {
                arm: [
                    float(np.median([r["arms"][arm]["styles"][k] for r in measured]))
                    for k in range(config.episodes)
                ]
                for arm in ARMS
            },
            "stubborn_tc": {arm: curve(stubborn, arm) for arm in ARMS},
        },
        "config": {k: v for k, v in dataclasses.asdict(config).items() if k != "workers"},
    }


def run(config: TrainingConfig, progress=None) -> tuple[dict, list[dict]]:
    results = run_jobs(run_user, jobs(config), config.workers, progress)
    return summarize(results, config), results


def plot(figures: dict, path: str) -> None:
    """Median t_c over the training episodes in each arm (and the stubborn users'), and the
    median style."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    curves = figures["curves"]
    episodes = range(1, len(curves["tc"]["with"]) + 1)
    fig, (tc, style) = plt.subplots(1, 2, figsize=(11, 4))
    for arm, mark in (("with", "o-"), ("wrong_coaching", "^-."), ("without", "s--")):
        label = ARM_LABELS[arm]
        tc.plot(episodes, curves["tc"][arm], mark, label=label)
        tc.plot(episodes, curves["stubborn_tc"][arm], ":", color="0.5", lw=1)
        style.plot(episodes, curves["style"][arm], mark, label=label)
    tc.axhline(figures["tc0_median"] / 2, color="k", lw=0.8, ls="-.", label="half the start")
    tc.plot([], [], ":", color="0.5", label="stubborn users")
    tc.set(xlabel="training episode", ylabel="median t_c (lower is clearer)", ylim=(0, 1))
    tc.legend(fontsize=8)
    style.set(xlabel="training episode", ylabel="median style (1: the habit, 0: direct)")
    style.set_ylim(0, 1.05)
    style.legend(fontsize=8)
    fig.suptitle("Users learning to move clearly: the robot's feedback, a wrong one, the outcome")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    defaults = TrainingConfig()
    parser.add_argument(
        "--users", type=integer(2), default=defaults.users, help="learning users (30)"
    )
    parser.add_argument(
        "--stubborn", type=integer(0), default=defaults.stubborn, help="stubborn users (6)"
    )
    parser.add_argument(
        "--episodes", type=integer(WINDOW), default=defaults.episodes, help="training episodes (12)"
    )
    add_run_flags(parser, defaults.seed, defaults.workers, "training.png", "the curves")


def main(options: argparse.Namespace) -> dict:
    config = TrainingConfig(
        users=options.users,
        stubborn=options.stubborn,
        episodes=options.episodes,
        seed=options.seed,
        workers=options.workers,
    )
    total = config.users + config.stubborn
    print(
        f"assist bench training: {config.users} learning and {config.stubborn} stubborn users, "
        f"{config.episodes} training episodes per arm",
        file=sys.stderr,
    )
    with progress_bar(total, options.no_progress, "user", "training") as bar:
        figures, _ = run(config, progress=bar)
    if options.plot:
        plot(figures, options.plot)
        figures["plot"] = options.plot
    return figures


def report(figures: dict) -> list[str]:
    def by_arm(values: dict, spec: str = "") -> str:
        return ", ".join(f"{arm} {format(values[arm], spec)}" for arm in ARMS)

    halve, censored = figures["episodes_to_halve_tc"], figures["censored"]
    stubborn = figures["stubborn"]
    return [
        f"episodes to halve t_c (median): {by_arm(halve)} "
        f"(censored {' / '.join(str(censored[arm]) for arm in ARMS)} of "
        f"{figures['users_measured']})",
        f"ratio (without / with) {figures['ratio']}  95% low {figures['ratio_ci_low']}",
        f"stubborn t_c change: {by_arm(stubborn['tc_change'], '.3f')}  "
        f"(changes tried: {by_arm(stubborn['changes_tried'])})",
        f"post-test t_c: {by_arm(figures['post_tc'], '.3f')}  "
        f"(start median {figures['tc0_median']:.3f})",
        "post-test t_c gain of the feedback (other - with, 95%): "
        + ", ".join(
            f"over {arm} {g['mean']:+.3f} [{g['ci95'][0]:+.3f}, {g['ci95'][1]:+.3f}]"
            for arm, g in figures["post_tc_gain_over"].items()
            if g["mean"] is not None
        ),
        f"post-test time s: {by_arm(figures['final_time_s'], '.2f')}  "
        f"(pre-test {figures['pre_time_s']:.2f})",
        *([f"plot: {figures['plot']}"] if "plot" in figures else []),
    ]
