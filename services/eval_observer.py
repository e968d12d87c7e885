"""Offline evaluation of observer models (`assist eval --kind observer`): each guess is
scored under every version made before it (and the prior and a uniform answer): the log-loss
of what the user answered (a press when sure: every checkpoint's "not sure" and the press),
and whether the most probable answer was theirs."""

from __future__ import annotations

import numpy as np

from learners.intent.evaluation import BINS, calibration_bins, error_of_bins, guess_scores
from learners.legibility.committee import Committee, padded, replay_guesses
from learners.legibility.observer_belief import answer_observations, lineage, user_seed
from learners.legibility.population import committee_from
from protocols.messages import OBSERVER
from services.eval_common import EvalOptions, chosen_models, compare, recommendation_of, split_of
from services.population import prior_params
from services.store import Store


def evaluate_observer(store: Store, user: str, options: EvalOptions, progress=None) -> dict:
    """Observer versions on the guesses they had not seen (in this process: a belief's
    replay is sequential, and cheap)."""
    models = store.history(user, OBSERVER)
    chosen = chosen_models(user, "observer", models, options.versions)
    guesses = store.guesses(user)
    parents = {m["version"]: m["params"].get("parent") for m in models}
    split, fraction = split_of(options.split)
    held = guesses
    made_at = {g["model_version"]: i for i, g in enumerate(guesses)}  # the guess that made it
    if split == "holdout" and guesses:
        first = len(guesses) - max(1, round(fraction * len(guesses)))
        held = guesses[first:]
        chosen = [m for m in chosen if made_at.get(m["version"], -1) < first]

    def start(version: dict | None) -> Committee:
        """The prior a version's lineage began from (a population prior's, or flat)."""
        began = None if version is None else version["params"].get("prior_version")
        return committee_from(prior_params(store, began), user_seed(user))

    beliefs = {  # each version's belief: its lineage's guesses replayed in order
        f"v{m['version']}": replay_guesses(user, guesses, lineage(parents, m["version"]), start(m))
        for m in chosen
    }
    prior = start(next((m for m in models if m["current"]), None))  # where the user began
    rows, bins = [], {}
    offset = len(guesses) - len(held)
    if progress is not None and offset:  # the guesses before those held out: not scored, done
        progress(offset)
    for index, guess in enumerate(held, start=offset):
        observations = answer_observations(padded(guess["features"]), guess["answer"])
        answers = len(observations[-1][0]) + 1
        predictors = {}
        if "prior" in options.baseline_names:
            predictors["prior"] = prior
        for m in chosen:
            if made_at.get(m["version"], -1) < index:
                predictors[f"v{m['version']}"] = beliefs[f"v{m['version']}"]
        scores = {}
        for name, belief in predictors.items():
            per = [guess_scores(belief.predictive(f), a) for f, a in observations]
            scores[name] = {**per[-1], "log_loss": float(sum(p["log_loss"] for p in per))}
        if "uniform" in options.baseline_names:
            per = [guess_scores(np.full(answers, 1.0 / answers), a) for _, a in observations]
            scores["uniform"] = {**per[-1], "log_loss": float(sum(p["log_loss"] for p in per))}
        for name, s in scores.items():
            bins[name] = bins.get(name, np.zeros((BINS, 3))) + calibration_bins(
                np.array([s["confidence"]]), np.array([s["right"]])
            )
        rows.append(
            {
                "guess": guess["id"],
                "session": guess["session"],
                "query_index": guess["query_index"],
                "answer": guess["answer"],
                "stop": guess["query"].get("stop"),
                "pressed_at": guess["pressed_at"],
                "made_version": guess["model_version"],
                "scores": scores,
            }
        )
        if progress is not None:
            progress(1)
    names = [*options.baseline_names, *(f"v{m['version']}" for m in chosen)]
    aggregates = {}
    for name in names:
        scored = [r for r in rows if name in r["scores"]]
        if not scored:
            aggregates[name] = {"guesses": 0}
            continue
        stops = np.array([r["stop"] if r["stop"] is not None else np.nan for r in scored])
        right = np.array([r["scores"][name]["right"] for r in scored], dtype=float)
        which = np.minimum((np.nan_to_num(stops, nan=-1) * BINS).astype(int), BINS - 1)
        by_stop = [
            float(right[(which == b) & np.isfinite(stops)].mean())
            if np.any((which == b) & np.isfinite(stops))
            else None
            for b in range(BINS)
        ]
        aggregates[name] = {
            "guesses": len(scored),
            "log_loss": float(np.mean([r["scores"][name]["log_loss"] for r in scored])),
            "accuracy": float(right.mean()),
            "accuracy_by_stop": by_stop,
            "calibration_error": error_of_bins(bins[name]),
        }
    comparisons = [
        compare(rows, b, f"v{m['version']}", "log_loss", options.seed)  # loss: b - a is a gain
        for m in chosen
        for b in options.baseline_names
    ]
    pairs = {m["version"]: ("prior", f"v{m['version']}") for m in chosen}  # loss: prior - v
    recommendation = recommendation_of(models, comparisons, pairs, "the prior")
    return {
        "kind": "observer",
        "versions": [m["version"] for m in chosen],
        "current": recommendation["current"],
        "guesses": {"stored": len(guesses), "scored": len(rows)},
        "aggregates": aggregates,
        "comparisons": comparisons,
        "recommendation": recommendation,
        "episodes": rows,
    }
