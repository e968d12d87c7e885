"""`assist bench legibility`: does the robot learn how this observer reads its motion, and
does the motion it then makes read earlier?

Simulated observers (sim/observers.py; 30 by default, seeded) guess the goal of motions in
legibility scenes (sim/scenes.py: 3-5 objects in a row, so at least one goal lies between
two others). Each scene's query pool (learners/legibility/queries.py) is built once from its paths
(learners/legibility/legible.py `pool_paths`). A third of its motions (a path with its cues,
every stop of it) is held out per observer; queries come from the rest. The learner is the
service's: a committee of the three cues and the cue bank (learners/legibility/committee.py),
active queries by expected predictive information (learners/legibility/queries.py). Per
observer:

    active / random   30 queries chosen by the learner's rule or at random, the same
                      observer and answer noise; the cosine between the belief's mean cue
                      weights and the observer's (the bank's other cues 0) after each query
                      (alignment), the queries until it is at least 0.9 for good, and the
                      held-out log-loss gap after 30: the mean KL divergence from the
                      observer's own answer distribution to the belief's predictive, over
                      the held-out motions' stops (0 is the observer's own, "true-theta"
                      model), for every kind (`heldout_logloss_gap_by_kind`);
    misspecified      the same, active, for observers the model cannot represent (half
                      "l1", half "late");
    congruent         the negative control: active, from the pool's queries whose cues
                      always agree with the path (turned and preshaped to the true goal),
                      so the cue weights move together;
    no distractor     active, from the pool's queries with no cue toward the distractor
                      (neutral and congruent cues, no cue conflict);
    generation        for observers whose cue weights sum to at least half: each goal's
                      predictable motion, position-only legible motion and motion made
                      legible for the learned model (after the active run), scored by
                      P(the observer's answer is right) at 40% of the motion, from when
                      it is right for good (its likeliest answer; a fraction of the motion),
                      the trust
                      region's C/C*, and clearance of the grasp point from every box but the
                      goal (the 5 mm margin of issue 5). Each motion is then played by the
                      arm (learners/legibility/playback.py: the joints that follow the hand's
                      path and rotation) and scored on what the joints give; the arm's
                      collision spheres must keep the same margin.

`select_ms_p50` times one choice among 500 candidates by the learner (two members of 2000
particles each). `service`: one
guessing session of 30 queries by a simulated observer through a legibility service started
for the run (on free loopback ports, with a store of its own), end to end over Zenoh: the
queries answered, the observer model version stored, and the round trip from a guess to the
next snippet (p50, ms).
"""

from __future__ import annotations

import argparse
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass

import numpy as np

from bench.legibility_generation import interval, prior_mean
from bench.legibility_outside import (
    MODELS,
    PRIORS,
    OutsideConfig,
    population_jobs,
    split,
    summarize_both,
)
from bench.legibility_outside import jobs as outside_jobs
from bench.legibility_outside import observer_job as outside_job
from bench.legibility_outside import report as report_outside
from bench.legibility_outside import summarize as summarize_outside
from bench.legibility_pools import pools_of, scene_of
from cli.args import integer
from cli.progress import progress_bar
from learners.base.geometry import quat_to_matrix
from learners.legibility.committee import MEMBERS, POSTERIOR_SAMPLE, Committee, padded
from learners.legibility.legible import POSITION_ONLY, generate, predictable
from learners.legibility.legible_joints import on_joints
from learners.legibility.observer import (
    CUES,
    Layout,
    Theta,
    answer_probabilities,
    time_to_correct,
)
from learners.legibility.observer_belief import PARTICLES
from learners.legibility.playback import end_rotation, hand_rotations, track
from learners.legibility.queries import RULE, RULES, QuerySession, build_pool, choose_query
from learners.motion.chomp import ChompSettings
from sim.observers import SimulatedObserver, draw_observers
from sim.outside_observers import FAMILIES
from sim.panda import panda_model
from sim.workers import SPAWN, quiet_on_interrupt

CHECKPOINTS = (0, 1, 2, 3, 5, 10, 15, 20, 25, 30)
STOP_FOR_GENERATION = 0.4
CUE_HEAVY = 0.5  # observers whose orientation + aperture weights reach this are scored


@dataclass(frozen=True)
class LegibilityConfig:
    observers: int = 30
    queries: int = 30
    scenes: int = 5
    seed: int = 0
    workers: int = 2
    outside: int = 30  # observers per family outside the model's (bench/legibility_outside.py)
    outside_model: str = "committee"  # what the learner reads there (the service's: both)
    outside_prior: str = "population"  # where each starts: the others' posteriors, or flat
    outside_rule: str = RULE  # what active queries there are most informative about
    outside_generation: int = 6  # of those per family, whose learned legible motion is made


def cosine(a: np.ndarray, b: np.ndarray) -> float:
    return float(a @ b / (np.linalg.norm(a) * np.linalg.norm(b)))


def queries_to(curve: list[float], level: float) -> int | None:
    """The number of queries after which the alignment is at least `level` for good."""
    below = np.flatnonzero(np.asarray(curve) < level)
    if below.size == 0:
        return 0
    return None if below[-1] == len(curve) - 1 else int(below[-1] + 1)


def _run(observer: SimulatedObserver, layout: Layout, pool, queries: int, active: bool, seed: int):
    """One observer's query session by the learner (the service's: a committee over the
    cue bank, learners/legibility/committee.py): the alignment after each query of its
    mean cue weights with the observer's (three, the bank's others 0), and the session."""
    session = QuerySession(pool, Committee.from_prior(seed), active, seed)
    rng = np.random.default_rng([seed, 11])
    truth = padded(observer.weights)
    curve = [cosine(session.belief.mean().weights, truth)]
    for _ in range(queries):
        index = session.next_query()
        query = pool[index]
        seen = observer.features(layout, query.snippet)[query.stop_index]
        session.record(index, observer.answer(seen, rng))
        curve.append(cosine(session.belief.mean().weights, truth))
    return curve, session


def _heldout_gap(observer: SimulatedObserver, layout: Layout, belief, held: list) -> float:
    """Mean KL(observer's answers || belief's predictive) over the held-out motions' stops."""
    predictive = belief.predictive(np.array([q.features for q in held]))
    gaps = []
    for row, query in enumerate(held):
        truth = observer.answer_distribution(
            observer.features(layout, query.snippet)[query.stop_index]
        )
        gaps.append(float(np.sum(truth * (np.log(truth) - np.log(predictive[row])))))
    return float(np.mean(gaps))


def _p_correct_curve(observer: SimulatedObserver, layout: Layout, snippet, goal: int):
    features = observer.features(layout, snippet)
    return np.array([observer.answer_distribution(f)[goal] for f in features])


def _observer_job(args) -> dict:
    index, config, kind_observers = args
    model, misspecified = kind_observers
    scene_seed = config.seed * 1000 + index % config.scenes
    layout, fields, paths = pools_of(scene_seed)
    seed = config.seed * 100_000 + index
    whole = build_pool(layout, paths)
    pool, held = split(whole, np.random.default_rng([seed, 21]))
    # the controls read alignment alone, from the whole pool's subsets (a third fewer
    # motions would leave the congruent one fewer than 30 queries in a three-goal scene)
    congruent = [q for q in whole if q.orientation == q.aperture == "goal"]
    no_distractor = [q for q in whole if not q.cue_conflict]
    out: dict = {"observer": model.describe(), "misspecified_observer": misspecified.describe()}
    for name, observer, subset, active in (
        ("active", model, pool, True),
        ("random", model, pool, False),
        ("misspecified", misspecified, pool, True),
        ("congruent", model, congruent, True),
        ("no_distractor", model, no_distractor, True),
    ):
        curve, session = _run(observer, layout, subset, config.queries, active, seed)
        out[name] = {"curve": curve}
        if name in ("active", "random", "misspecified"):
            out[name]["heldout_logloss_gap"] = _heldout_gap(observer, layout, session.belief, held)
        if name == "active":
            learned = session.belief.sample(POSTERIOR_SAMPLE)
            prior = prior_mean(Committee.from_prior(seed))
    if model.weights[1:].sum() >= CUE_HEAVY:
        out["generation"] = _generation(model, scene_seed, layout, fields, learned, prior)
    return out


def _generation(
    observer, scene_seed: int, layout: Layout, fields, learned: Theta, prior: Theta
) -> dict:
    """Each goal's four motions, as the arm plays them: tracked (`track`), and the three
    legible ones (position-only, for the prior's mean, for the learned posterior averaged
    over its sample) then optimised on the joints (learners/legibility/legible_joints.py);
    scored on the hand motion the joints give, their clearance on the arm's collision
    spheres, and the trust region on the motion made and on the one played."""
    settings = ChompSettings()
    scene, start_joints = scene_of(scene_seed)
    robot = panda_model()
    start = quat_to_matrix(scene.start_orientation)
    rows = []
    for goal in range(len(layout.goals)):
        learned_motion = generate(layout, goal, learned, fields[goal])
        prior_motion = generate(layout, goal, prior, fields[goal])
        position_motion = generate(layout, goal, POSITION_ONLY, fields[goal], cues=False)
        end = end_rotation(scene, goal)
        tracked = {
            name: track(
                robot, start_joints, snippet, hand_rotations(snippet, start, end), fields[goal]
            )
            for name, snippet in (
                ("predictable", predictable(layout, goal)),
                ("position_only", position_motion.snippet),
                ("prior_legible", prior_motion.snippet),
                ("learned", learned_motion.snippet),
            )
        }
        # the legible ones then optimised on the joints, for the model each was made for
        on_arm = {
            name: on_joints(robot, layout, goal, theta, fields[goal], tracked[name])
            for name, theta in (
                ("position_only", POSITION_ONLY),
                ("prior_legible", prior),
                ("learned", learned),
            )
        }
        played = {"predictable": tracked["predictable"], **on_arm}
        motions = {name: p.snippet for name, p in played.items()}
        curves = {n: _p_correct_curve(observer, layout, s, goal) for n, s in motions.items()}
        at = round(STOP_FOR_GENERATION * (len(learned_motion.snippet.times) - 1))
        rows.append(
            {
                "p_correct_at_0_4": {n: float(c[at]) for n, c in curves.items()},
                "time_to_correct": {
                    n: time_to_correct(
                        motions[n].times,
                        np.array(
                            [
                                observer.answer_distribution(f)
                                for f in observer.features(layout, motions[n])
                            ]
                        ),
                        goal,
                    )
                    / motions[n].times[-1]
                    for n in curves
                },
                "curves": {n: c.tolist() for n, c in curves.items()},
                "cost_ratio": max(
                    learned_motion.cost_ratio,
                    prior_motion.cost_ratio,
                    position_motion.cost_ratio,
                    *(m.cost_ratio for m in on_arm.values()),
                ),
                "joint_gain": on_arm["learned"].legibility - on_arm["learned"].started_from,
                "collision_free": min(
                    learned_motion.clearance, prior_motion.clearance, position_motion.clearance
                )
                >= settings.margin,
                "arm_collision_free": min(p.clearance for p in played.values()) >= settings.margin,
                "tracking_error": max(p.tracking_error for p in tracked.values()),
            }
        )
    return {"motions": rows}


def select_timing(repeats: int = 15, candidates: int = 500, seed: int = 0) -> float:
    """The p50 time of one choice among `candidates` stops' features with a belief of
    PARTICLES particles after a few updates (ms)."""
    layout, _, paths = pools_of(seed * 1000)
    pool = build_pool(layout, paths)
    features = np.array([q.features for q in pool])
    features = np.concatenate([features] * (candidates // len(features) + 1))[:candidates]
    belief = Committee.from_prior(seed)
    rng = np.random.default_rng(seed)
    for i in rng.choice(len(pool), 5, replace=False):
        p = answer_probabilities(features[i, :, : len(CUES)], POSITION_ONLY)[0]
        belief.update([(features[i], int(np.argmax(p)))])
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        choose_query(belief, features, set(), True, rng)
        times.append((time.perf_counter() - start) * 1e3)
    return float(np.median(times))


def measure_service(queries: int, seed: int) -> dict:
    """A simulated observer's guessing session through a legibility service of its own."""
    import tempfile

    import zenoh

    from clients.guesser import GuessingClient, run_simulated_guesser
    from services.bus import zenoh_config
    from services.supervisor import Supervisor

    observer = draw_observers(1, seed + 7)[0]
    with tempfile.TemporaryDirectory(prefix="assist-legibility-") as folder:
        db = f"{folder}/store.db"
        with Supervisor.on_free_ports(("legibility",), extra={"legibility": ["--db", db]}) as run:
            run.wait_ready()
            with zenoh.open(zenoh_config(connect=run.client_endpoints())) as zsession:
                client = GuessingClient(zsession, "bench-observer", "bench")
                session = run_simulated_guesser(
                    client, observer, seed * 1000, queries, np.random.default_rng(seed)
                )
    return {
        "queries": session["last"]["answered"],
        "model_version": session["last"]["model_version"],
        "roundtrip_ms_p50": float(np.median(session["roundtrip_ms"])),
        "roundtrip_ms_p99": float(np.percentile(session["roundtrip_ms"], 99)),
    }


def _median_curve(rows: list[dict], name: str) -> list[float]:
    return np.median(np.array([r[name]["curve"] for r in rows]), axis=0).tolist()


def _queries(rows: list[dict], name: str, queries: int) -> list[int]:
    """Queries to alignment 0.9 per observer; one never there counts as queries + 1."""
    counts = [queries_to(r[name]["curve"], 0.9) for r in rows]
    return [queries + 1 if c is None else c for c in counts]


def summarize(rows: list[dict], config: LegibilityConfig, select_ms: float, service: dict) -> dict:
    q = config.queries
    at = {k: k for k in CHECKPOINTS if k <= q}
    curves = {n: _median_curve(rows, n) for n in ("active", "random", "misspecified")}
    curves["congruent"] = _median_curve(rows, "congruent")
    curves["no_distractor"] = _median_curve(rows, "no_distractor")
    counts = {n: _queries(rows, n, q) for n in ("active", "random", "congruent")}
    active_q, random_q = (float(np.median(counts[n])) for n in ("active", "random"))
    generated = [m for r in rows if "generation" in r for m in r["generation"]["motions"]]
    kinds = ("predictable", "position_only", "prior_legible", "learned")
    generation: dict = {"observers": sum("generation" in r for r in rows), "motions": 0}
    if generated:  # none when no observer reads the hand's cues for half its weight
        gains = np.array(
            [
                np.mean([m["p_correct_at_0_4"][k] for m in r["generation"]["motions"]])
                for r in rows
                if "generation" in r
                for k in ("learned", "prior_legible")
            ]
        ).reshape(-1, 2)
        gains = gains[:, 0] - gains[:, 1]  # per observer, learned minus prior-legible
        low, high = interval(gains, config.seed)
        generation.update(
            motions=len(generated),
            learned_minus_prior_legible_at_0_4=float(gains.mean()),
            learned_minus_prior_legible_at_0_4_ci_low=low,
            learned_minus_prior_legible_at_0_4_ci_high=high,
            p_correct_at_0_4={
                n: float(np.mean([m["p_correct_at_0_4"][n] for m in generated])) for n in kinds
            },
            time_to_correct={
                n: float(np.mean([m["time_to_correct"][n] for m in generated])) for n in kinds
            },
            max_cost_ratio=float(max(m["cost_ratio"] for m in generated)),
            joint_gain_mean=float(np.mean([m["joint_gain"] for m in generated])),
            collision_free_rate=float(np.mean([m["collision_free"] for m in generated])),
            arm_collision_free_rate=float(np.mean([m["arm_collision_free"] for m in generated])),
            tracking_error_max_m=float(max(m["tracking_error"] for m in generated)),
            tracked_within_1cm_rate=float(
                np.mean([m["tracking_error"] <= 0.01 for m in generated])
            ),
            curves={
                n: np.mean([m["curves"][n] for m in generated], axis=0).tolist() for n in kinds
            },
        )
    return {
        "config": {
            "observers": config.observers,
            "queries": q,
            "scenes": config.scenes,
            "seed": config.seed,
            "particles": PARTICLES,
            "learner": {"members": dict(MEMBERS), "rule": RULE},
            "held_out": "a third of each scene's motions, every stop of each",
        },
        "active": {
            "alignment_at_20": curves["active"][min(20, q)],
            "queries_to_alignment_0_9": active_q,
            "queries_to_alignment_0_9_mean": float(np.mean(counts["active"])),
            "alignment": {str(k): curves["active"][k] for k in at},
        },
        "random": {
            "alignment_at_20": curves["random"][min(20, q)],
            "queries_to_alignment_0_9": random_q,
            "queries_to_alignment_0_9_mean": float(np.mean(counts["random"])),
            "alignment": {str(k): curves["random"][k] for k in at},
        },
        "queries_to_alignment_ratio_random_active": random_q / max(active_q, 1e-9),
        "heldout_logloss_gap_at_30": float(
            np.median([r["active"]["heldout_logloss_gap"] for r in rows])
        ),
        "heldout_logloss_gap_by_kind": {  # whole motions held out; median over observers
            name: float(np.median([r[name]["heldout_logloss_gap"] for r in rows]))
            for name in ("active", "random", "misspecified")
        },
        "misspecified": {
            "alignment_at_30": curves["misspecified"][min(30, q)],
            "alignment": {str(k): curves["misspecified"][k] for k in at},
        },
        "congruent": {
            "alignment_at_20": curves["congruent"][min(20, q)],
            "queries_to_alignment_0_9": float(np.median(counts["congruent"])),
            "alignment": {str(k): curves["congruent"][k] for k in at},
        },
        "no_distractor": {"alignment_at_20": curves["no_distractor"][min(20, q)]},
        "select_ms_p50": select_ms,
        "generation": generation,
        "service": service,
        "curves": {"alignment": curves, "p_correct": generation.get("curves")},
        "observers": [r["observer"] for r in rows],
    }


def run(config: LegibilityConfig, progress=None) -> dict:
    models = draw_observers(config.observers, config.seed, "model")
    half = (config.observers + 1) // 2
    odd = draw_observers(half, config.seed, "l1") + draw_observers(
        config.observers - half, config.seed, "late"
    )
    jobs = [(i, config, (models[i], odd[i])) for i in range(config.observers)]
    outside = OutsideConfig(
        config.outside,
        config.queries,
        config.scenes,
        config.seed,
        config.outside_model,
        config.outside_prior,
        config.outside_rule,
        config.outside_generation,
    )
    rows, outside_rows = [], []
    with ProcessPoolExecutor(
        config.workers, mp_context=SPAWN, initializer=quiet_on_interrupt
    ) as pool:
        for row in pool.map(_observer_job, jobs):
            rows.append(row)
            if progress is not None:
                progress.update(1)
        for row in pool.map(outside_job, outside_jobs(outside) if config.outside else []):
            outside_rows.append(row)
            if progress is not None:
                progress.update(1)
        population_rows = []
        if config.outside and config.outside_prior == "population":
            for row in pool.map(outside_job, population_jobs(outside, outside_rows)):
                population_rows.append(row)
                if progress is not None:
                    progress.update(1)
    service = measure_service(config.queries, config.seed)
    figures = summarize(rows, config, select_timing(seed=config.seed), service)
    if population_rows:
        figures["outside"] = summarize_both(outside_rows, population_rows, outside)
    elif outside_rows:
        figures["outside"] = summarize_outside(outside_rows, outside)
    return figures


def work_of(config: LegibilityConfig) -> int:
    """The observers a run scores, for its progress bar."""
    again = 2 if config.outside_prior == "population" else 1
    return config.observers + again * config.outside * len(FAMILIES)


def plot(figures: dict, path: str) -> None:
    """RSS 2013's plot: P(correct) over the motion per kind, and the learning curves."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (left, right) = plt.subplots(1, 2, figsize=(10, 3.8))
    p = figures["curves"]["p_correct"] or {}
    for name, label in (
        ("predictable", "predictable"),
        ("position_only", "legible, position-only model"),
        ("prior_legible", "legible, the prior's mean"),
        ("learned", "legible, learned model"),
    ):
        if name in p:
            left.plot(np.linspace(0, 1, len(p[name])), p[name], label=label)
    left.axvline(STOP_FOR_GENERATION, color="0.6", ls=":", lw=1)
    left.set_xlabel("fraction of the motion")
    left.set_ylabel("P(observer's guess is right)")
    left.set_ylim(0, 1)
    left.legend(fontsize=8, loc="upper left")
    left.grid(alpha=0.3)
    for name, style in (
        ("active", "o-"),
        ("random", "s--"),
        ("misspecified", "^-."),
        ("congruent", "x:"),
    ):
        curve = figures["curves"]["alignment"][name]
        right.plot(range(len(curve)), curve, style, ms=3, label=name.replace("_", " "))
    right.axhline(0.9, color="0.6", lw=1)
    right.set_xlabel("queries")
    right.set_ylabel("median cosine(learned, true cue weights)")
    right.set_ylim(0.5, 1.0)
    right.legend(fontsize=8, loc="lower right")
    right.grid(alpha=0.3)
    fig.suptitle("Learning how each observer reads the robot's motion")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    defaults = LegibilityConfig()
    parser.add_argument(
        "--observers", type=integer(1), default=defaults.observers, help="observers (30)"
    )
    parser.add_argument(
        "--queries", type=integer(1), default=defaults.queries, help="queries each (30)"
    )
    parser.add_argument(
        "--scenes", type=integer(1), default=defaults.scenes, help="legibility scenes (5)"
    )
    parser.add_argument("--seed", type=integer(0), default=defaults.seed, help="seed (0)")
    parser.add_argument(
        "--outside",
        type=integer(0),
        default=defaults.outside,
        help=f"observers per family outside the model's, {len(FAMILIES)} families "
        f"({defaults.outside}; 0: none)",
    )
    parser.add_argument(
        "--outside-model",
        choices=MODELS,
        default=defaults.outside_model,
        help="what the learner reads of those observers' motions: the observer model's three "
        "cues, the bank of eight (learners/legibility/cue_bank.py), or a committee of both "
        "weighed by evidence (learners/legibility/committee.py; the service's, the default)",
    )
    parser.add_argument(
        "--outside-prior",
        choices=PRIORS,
        default=defaults.outside_prior,
        help="where each of those observers' learner starts: every other observer's "
        "posterior (leave one out, the default; runs them twice) or the flat prior",
    )
    parser.add_argument(
        "--outside-rule",
        choices=RULES,
        default=defaults.outside_rule,
        help=f"what active queries there are most informative about: theta (mi), the "
        f"answers over the pool (epig), or drawn in proportion to that (epig-power; "
        f"{defaults.outside_rule} by default, the service's)",
    )
    parser.add_argument(
        "--outside-generation",
        type=integer(0),
        default=defaults.outside_generation,
        help="of those observers, how many per family get legible motion made for what was "
        f"learned of them, against motion made for the prior ({defaults.outside_generation}; "
        "seconds each)",
    )
    parser.add_argument(
        "--workers", type=integer(1), default=defaults.workers, help="processes (2)"
    )
    parser.add_argument(
        "--plot", default="legibility.png", help="PNG of the curves (legibility.png); '' none"
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def main(options: argparse.Namespace) -> dict:
    config = LegibilityConfig(
        options.observers,
        options.queries,
        options.scenes,
        options.seed,
        options.workers,
        options.outside,
        options.outside_model,
        options.outside_prior,
        options.outside_rule,
        options.outside_generation,
    )
    print(
        f"assist bench legibility: {config.observers} simulated observers, "
        f"{config.queries} queries each",
        file=sys.stderr,
    )
    with progress_bar(work_of(config), options.no_progress, "observer", "legibility") as bar:
        figures = run(config, progress=bar)
    if options.plot:
        plot(figures, options.plot)
        figures["plot"] = options.plot
    return figures


def report(figures: dict) -> list[str]:
    generation = figures["generation"]
    lines = [
        f"alignment after 20 queries: active {figures['active']['alignment_at_20']:.3f}, "
        f"random {figures['random']['alignment_at_20']:.3f}, "
        f"congruent {figures['congruent']['alignment_at_20']:.3f}",
        f"queries to alignment 0.9 (median, mean): active "
        f"{figures['active']['queries_to_alignment_0_9']}, "
        f"{figures['active']['queries_to_alignment_0_9_mean']:.1f}; random "
        f"{figures['random']['queries_to_alignment_0_9']}, "
        f"{figures['random']['queries_to_alignment_0_9_mean']:.1f}",
        f"misspecified alignment after 30: {figures['misspecified']['alignment_at_30']:.3f}",
        f"held-out log-loss gap after 30: {figures['heldout_logloss_gap_at_30']:.4f} nats",
        f"select: {figures['select_ms_p50']:.1f} ms p50 (500 candidates, {RULE}, committee)",
    ]
    if generation["motions"]:
        g = generation["p_correct_at_0_4"]
        lines += [
            f"P(correct) at 40%: predictable {g['predictable']:.3f}, position-only "
            f"{g['position_only']:.3f}, prior-legible {g['prior_legible']:.3f}, learned "
            f"{g['learned']:.3f} (learned - prior-legible "
            f"{generation['learned_minus_prior_legible_at_0_4']:+.3f} "
            f"[{generation['learned_minus_prior_legible_at_0_4_ci_low']:+.3f}, "
            f"{generation['learned_minus_prior_legible_at_0_4_ci_high']:+.3f}])",
            "right for good from (fraction of the motion): "
            + ", ".join(f"{n} {v:.2f}" for n, v in generation["time_to_correct"].items()),
            f"max C/C* {generation['max_cost_ratio']:.3f}, collision-free "
            f"{generation['collision_free_rate']:.3f} (grasp point), "
            f"{generation['arm_collision_free_rate']:.3f} (arm); played within 1 cm: "
            f"{generation['tracked_within_1cm_rate']:.3f} (worst "
            f"{generation['tracking_error_max_m'] * 1000:.1f} mm)",
        ]
    service = figures["service"]
    lines.append(
        f"through the services: {service['queries']} queries, guess to next snippet "
        f"{service['roundtrip_ms_p50']:.1f} ms p50"
    )
    if "outside" in figures:
        lines += report_outside(figures["outside"])
    if "plot" in figures:
        lines.append(f"plot: {figures['plot']}")
    return lines
