"""Offline evaluation of goal models (`assist eval --kind goal`).

Each demo's *user* input (not the blended command: the robot's share is no evidence of the
user's goal) is replayed through the predictor of every version that had not seen it, and of
each baseline, and scored against the goal the user reached (learners/intent/evaluation.py). Which
versions score which demos is the split:

    prequential    a version scores the demos stored after the demo it was learned from
                   (the default); `learned` scores each demo with the newest version before it
    holdout:F      the last fraction F of the demos are held out; the versions learned
                   before the first of them score them all (later ones saw some)

Baselines: `default` (the default weights along the scene's clear routes: what learning is
measured against), `straight` (the default weights along straight lines: what a new user is
served), `uniform` (1/G throughout) and `nearest` (each tick, P(g) proportional to exp(-beta x
the straight distance to g's nearest grasp): position alone, no evidence of progress).
`served` is, per demo, what the user actually got: the predictor the version live during it
served (learners/costs/selection.py: its learned weights, the default weights along routes, or
along straight lines; straight lines before any version). A gain over `default` that the
served predictor already had is no gain to the user, so each version is compared with both.
Demos the rejection rule dropped (weight 0: the robot bent them) are scored too, every
predictor on them, in a column of their own (`rejected`, `rejected_comparisons`): which demos
are dropped depends on what was served (a demo goes where the served predictor was wrong
while the robot led), so leaving them out would favour it. Demos that reached no goal have
no truth to score against and are counted.
"""

from __future__ import annotations

import functools
import warnings
from typing import NamedTuple

import numpy as np

from learners.assist.effort import EFFORT_FIGURES, demo_effort
from learners.base.scene import Scene
from learners.costs.selection import START
from learners.intent.evaluation import BINS, belief_bins, episode_scores, error_of_bins
from learners.intent.features import DEFAULT_WEIGHTS, StraightLineCost
from learners.intent.prediction import DEFAULT_BETA, GoalPredictor
from learners.intent.replay import EpisodeReplay, beliefs
from protocols.messages import GOAL_WEIGHTS
from services.eval_common import EvalOptions, chosen_models, compare, recommendation_of, split_of
from services.store import Store

LEARNED = "learned"  # per demo, the newest version before it
SERVED = "served"  # per demo, the predictor the user was served
SERVED_AS = {"default_routes": "default", "default_straight": "straight"}  # candidate -> name
CHUNK = 8  # demos a worker replays together (their belief recursions batched)


class GoalTask(NamedTuple):
    """One demo to replay: where to read it, its true goal, the versions' weights to replay
    along routes by name, which of them is `learned` and which predictor is `served` (None:
    not known), the baselines, the stride."""

    source: tuple
    goal: int
    routed: dict[str, list[float]]
    learned: str | None
    served: str | None
    baselines: tuple[str, ...]
    stride: int


_READERS: dict[str, Store] = {}  # per process: the stores replays read from


def _read_demo(where, row_id: int) -> dict:
    """A demo's trajectories as arrays, read where it is replayed (a worker process opens the
    store's file once): the main process does not decode and send every demo. `where`: the
    file, or (in this process) the store itself."""
    if isinstance(where, Store):
        return where.demo(row_id, arrays=True)
    key = str(where)
    if key not in _READERS:
        _READERS[key] = Store(where)
    return _READERS[key].demo(row_id, arrays=True)


def close_readers() -> None:
    """Close the stores this process opened to read demos from (at an evaluation's end)."""
    while _READERS:
        _READERS.popitem()[1].close()


def _goal_beliefs(tasks: list, batched: bool = True) -> list[tuple[dict[str, np.ndarray], dict]]:
    """Each predictor's belief (ticks, G) on each demo's user input, and the demo's effort
    figures (learners/assist/effort.py): per task, the weights
    to replay along the scene's clear routes by name, and the baselines. Batched, the
    recursions of all the demos' route and straight predictors run together
    (learners/intent/replay.py); else each (demo, predictor) is a live GoalPredictor of its own fed
    the same steps one at a time (the same beliefs, to rounding: the baseline batching is
    timed against)."""
    replays, plans, demos = [], [], []
    for task in tasks:
        demo = _read_demo(*task.source)
        demos.append(demo)
        scene = Scene.from_dict(demo["scene"])
        replay = EpisodeReplay(scene, demo, stride=task.stride)
        wanted = {*task.baselines, task.served}  # the served predictor may be no baseline
        named = {"default": DEFAULT_WEIGHTS, **task.routed} if "default" in wanted else task.routed
        plan = []  # (names, their weights, along routes)
        if named:
            plan.append((list(named), np.stack([np.asarray(w) for w in named.values()]), True))
        if "straight" in wanted:
            plan.append((["straight"], DEFAULT_WEIGHTS[None], False))
        replays.append((scene, replay))
        plans.append(plan)
    if batched:
        evidence = [
            replay.evidence(weights, routes=routes)
            for (_, replay), plan in zip(replays, plans, strict=True)
            for _, weights, routes in plan
        ]
        believed = iter(beliefs(evidence))
    else:
        believed = iter(
            [
                replay.live_beliefs(
                    GoalPredictor(
                        scene.goal_set(), w, obstacles=scene.obstacles if routes else None
                    )
                )
                for w in weights
            ]
            for (scene, replay), plan in zip(replays, plans, strict=True)
            for _, weights, routes in plan
        )
    out = []
    for task, demo, (scene, replay), plan in zip(tasks, demos, replays, plans, strict=True):
        baselines = task.baselines
        counts = replay.weights_per_step.astype(int)
        per = {}
        for names, _, _ in plan:
            for name, belief in zip(names, next(believed), strict=True):
                per[name] = np.repeat(belief, counts, axis=0)
        goals = scene.goal_set()
        if "uniform" in baselines:
            per["uniform"] = np.full((int(counts.sum()), len(goals.goals)), 1.0 / len(goals.goals))
        if "nearest" in baselines:
            cost = StraightLineCost(DEFAULT_WEIGHTS, goals.positions, goals.quats)
            to_go = goals.per_goal_min(
                cost.costs(np.asarray(demo["position"]), np.asarray(demo["orientation"]))
            )
            p = np.exp(-DEFAULT_BETA * (to_go - to_go.min(axis=1, keepdims=True)))
            per["nearest"] = p / p.sum(axis=1, keepdims=True)
        out.append((per, demo_effort(demo, goals)))
    return out


def _seen_by(model: dict, demo: dict) -> bool:
    """Whether a version had this demo to learn from (by the link, else by the clock)."""
    if model.get("learned_from") is not None:
        return demo["id"] <= model["learned_from"]
    return demo["created_at"] <= model["created_at"]


def _score_chunk(tasks: list, batched: bool = True) -> list[tuple[dict, dict, dict]]:
    """Some demos' scores and calibration bins under each predictor, and their effort
    figures (in a worker process)."""
    out = []
    for task, (per, effort) in zip(tasks, _goal_beliefs(tasks, batched), strict=True):
        scores = {name: episode_scores(b, task.goal) for name, b in per.items()}
        bins = {name: belief_bins(b, task.goal) for name, b in per.items()}
        for alias, name in ((LEARNED, task.learned), (SERVED, task.served)):
            if name is not None:  # another name for a predictor scored already
                scores[alias], bins[alias] = scores[name], bins[name]
        out.append((scores, bins, effort))
    return out


def _map(function, chunks: list[list], pool, progress=None):
    """`function` over chunks of tasks in order, in `pool` (None: here), counting each task
    done."""
    results = map(function, chunks) if pool is None else pool.map(function, chunks)
    for chunk, result in zip(chunks, results, strict=True):
        yield result
        if progress is not None:
            progress(len(chunk))


def score_tasks(
    tasks: list, pool=None, progress=None, batched: bool = True
) -> list[tuple[dict, dict, dict]]:
    """Every task's scores, bins and effort, in order: chunks replayed together, in `pool`."""
    chunks = [tasks[k : k + CHUNK] for k in range(0, len(tasks), CHUNK)]
    score = functools.partial(_score_chunk, batched=batched)
    return [pair for chunk in _map(score, chunks, pool, progress) for pair in chunk]


def _served(models: dict[int, dict], live: int | None) -> tuple[str | None, dict]:
    """The predictor a demo's user was served, by the version live during it (none: what a
    new user gets): its name here (None for a version the store no longer has), and the
    weights to replay for it along routes, by that name."""
    if live is None:
        return SERVED_AS[START], {}
    model = models.get(live)
    if model is None:
        return None, {}
    candidate = model["params"].get("served", "learned")
    if candidate in SERVED_AS:
        return SERVED_AS[candidate], {}
    return f"v{live}", {f"v{live}": model["params"]["weights"]}


def goal_plan(store: Store, user: str, options: EvalOptions) -> dict:
    """What a user's goal evaluation replays (`tasks`: one per demo scored) and what its
    result is assembled from."""
    models = store.history(user, GOAL_WEIGHTS)
    chosen = chosen_models(user, "goal", models, options.versions)
    baselines = options.baseline_names
    split, fraction = split_of(options.split)
    demos = store.demos(user, columns=False)  # the trajectories are read where replayed
    skipped = {"no_goal": 0, "no_scene": 0}
    usable = []
    for demo in demos:
        if demo["at_goal"] is None:
            skipped["no_goal"] += 1
        elif not demo["scene"]:
            skipped["no_scene"] += 1
        else:
            usable.append(demo)
    held = usable
    if split == "holdout":
        first = len(usable) - max(1, round(fraction * len(usable))) if usable else 0
        held = usable[first:]
        if held:
            chosen = [m for m in chosen if not _seen_by(m, held[0])]
    tasks, newest_of, served_of = [], [], []
    by_version = {m["version"]: m for m in models}
    for demo in held:
        eligible = [m for m in chosen if not _seen_by(m, demo)]
        anchor = held[0] if split == "holdout" else demo  # what "before" means
        earlier = [m for m in models if not _seen_by(m, anchor)]
        newest = earlier[-1] if earlier else None
        routed = {f"v{m['version']}": m["params"]["weights"] for m in eligible}
        if newest is not None and f"v{newest['version']}" not in routed:
            routed[f"v{newest['version']}"] = newest["params"]["weights"]
        replayed = (
            (store.path, demo["id"]) if str(store.path) != ":memory:" else (store, demo["id"])
        )
        learned = None if newest is None else f"v{newest['version']}"
        served, weights = _served(by_version, demo["model_version"])
        routed = {**routed, **weights}
        tasks.append(
            GoalTask(replayed, demo["at_goal"], routed, learned, served, baselines, options.stride)
        )
        newest_of.append(newest)
        served_of.append(served)
    return {
        "models": models,
        "chosen": chosen,
        "demos": demos,
        "skipped": skipped,
        "held": held,
        "newest_of": newest_of,
        "served_of": served_of,
        "tasks": tasks,
    }


def _aggregate(rows: list[dict], bins: dict[str, np.ndarray], name: str) -> dict:
    scored = [r["scores"][name] for r in rows if name in r["scores"]]
    if not scored:
        return {"episodes": 0}
    by_seen = np.array([s["accuracy_by_seen"] for s in scored], dtype=float)
    with warnings.catch_warnings():  # a bin no episode reached is NaN, and says so
        warnings.simplefilter("ignore", RuntimeWarning)
        seen = np.nanmean(by_seen, axis=0)
    return {
        "episodes": len(scored),
        "mean_log_p": float(np.mean([s["mean_log_p"] for s in scored])),
        "accuracy": float(np.mean([s["accuracy"] for s in scored])),
        "accuracy_by_seen": seen.tolist(),
        "settled_at": float(np.mean([s["settled_at"] for s in scored])),
        "brier": float(np.mean([s["brier"] for s in scored])),
        "calibration_error": error_of_bins(bins[name]) if name in bins else None,
    }


def effort_by_arbitration(rows: list[dict]) -> dict[str, dict]:
    """Per arbitration the user's demos were assisted by, the means of their effort figures
    (every scored demo, the rejected ones too: what assisting cost the user is not a
    matter of what the learner may learn from)."""
    out: dict[str, dict] = {}
    for name in sorted({r["arbitration"] for r in rows}):
        mine = [r["effort"] for r in rows if r["arbitration"] == name]
        out[name] = {
            "demos": len(mine),
            **{k: float(np.mean([e[k] for e in mine])) for k in EFFORT_FIGURES},
        }
    return out


def goal_result(plan: dict, options: EvalOptions, scored: list) -> dict:
    """A user's goal evaluation from its plan and its tasks' scores."""
    models, chosen, held = plan["models"], plan["chosen"], plan["held"]
    demos, skipped, newest_of = plan["demos"], plan["skipped"], plan["newest_of"]
    baselines = options.baseline_names
    rows, bins, rejected_bins = [], {}, {}
    for demo, newest, served, (scores, demo_bins, effort) in zip(
        held, newest_of, plan["served_of"], scored, strict=True
    ):
        rejected = float(demo["weight"]) <= 0.0
        target = rejected_bins if rejected else bins
        for name, counts in demo_bins.items():
            target[name] = target.get(name, np.zeros((BINS, 3))) + counts
        shown = [m for m in chosen if f"v{m['version']}" in scores]
        rows.append(
            {
                "demo": demo["id"],
                "demo_id": demo["demo_id"],
                "session": demo["session"],
                "session_started_at": demo["session_started_at"],
                "episode": demo["episode"],
                "goal": demo["at_goal"],
                "ticks": demo["ticks"],
                "weight": demo["weight"],
                "rejected": rejected,
                "reason": demo["weight_reason"],
                "arbitration": demo["arbitration"],
                "effort": effort,
                "predicted_by": demo["model_version"],
                "learned_version": None if newest is None else newest["version"],
                "served": served,
                "scores": {
                    k: scores[k]
                    for k in (*baselines, *(f"v{m['version']}" for m in shown), LEARNED, SERVED)
                    if k in scores
                },
            }
        )
    kept = [r for r in rows if not r["rejected"]]
    dropped = [r for r in rows if r["rejected"]]
    names = [*baselines, *(f"v{m['version']}" for m in chosen), LEARNED, SERVED]
    aggregates = {n: _aggregate(kept, bins, n) for n in names}
    compared = [
        (a, b)
        for a in (*(f"v{m['version']}" for m in chosen), LEARNED, SERVED)
        for b in (*baselines, SERVED)
        if a != b
    ]
    comparisons = [compare(kept, a, b, "mean_log_p", options.seed) for a, b in compared]
    pairs = {m["version"]: (f"v{m['version']}", "default") for m in chosen}
    recommendation = recommendation_of(models, comparisons, pairs, "the default weights")
    return {
        "kind": "goal",
        "versions": [m["version"] for m in chosen],
        "current": recommendation["current"],
        "served": {f"v{m['version']}": m["params"].get("served", "learned") for m in chosen},
        "demos": {
            "stored": len(demos),
            "scored": len(kept),
            "rejected": len(dropped),
            **skipped,
        },
        "aggregates": aggregates,
        "effort": effort_by_arbitration(rows),
        "rejected": {n: _aggregate(dropped, rejected_bins, n) for n in names},
        "comparisons": comparisons,
        "rejected_comparisons": [
            compare(dropped, a, b, "mean_log_p", options.seed) for a, b in compared
        ],
        "recommendation": recommendation,
        "episodes": rows,
    }
