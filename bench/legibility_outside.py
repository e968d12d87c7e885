"""`assist bench legibility`'s section `outside`: does the legibility learner learn observers
it was not built around (sim/outside_observers.py: inverse planning, heading, time to
contact, pointing, grasp fit, nearness, mixtures)?

Per family, `per_family` observers, each in one of `scenes` legibility scenes. A third of the
scene's motions (a path with its cues: every stop of it) is held out, chosen at random per
observer; queries come from the rest, 30 by mutual information (active) and 30 at random,
the same observer and answer noise. After 0, 10, 20 and 30 answers the held-out log-loss is
the mean over the held-out queries of -sum_a P_observer(a) log P_model(a), in nats per
answer; the observer's own entropy (mean H(P_observer)) is the least any model can reach.

    gap_closed_at_30              (prior - learned) / (prior - own entropy), of the means
                                  over observers (prior: the loss with no answers)
    active_minus_random_at_N      the mean over observers of active's loss minus random's,
                                  with a paired bootstrap 95% interval (`_ci_low`, `_ci_high`)

Pooled over every family, and per family under `families.<family>`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bench.legibility_generation import generation_figures, generation_of, interval, prior_mean
from bench.legibility_pools import pools_of
from learners.legibility.committee import MEMBERS, Committee
from learners.legibility.cue_bank import BANK
from learners.legibility.observer import CUES
from learners.legibility.observer_belief import ObserverBelief
from learners.legibility.population import mixture, posterior_rows
from learners.legibility.queries import QuerySession, build_pool
from sim.observers import KINDS, draw_observers
from sim.outside_observers import FAMILIES, draw_outside

AT = (0, 10, 20, 30)
MODELS = {  # what the learner reads: the three cues, the bank, or both, weighed by evidence
    "cues": {"cues": len(CUES)},
    "bank": {"bank": len(BANK)},
    "committee": MEMBERS,
}
PRIORS = ("flat", "population")
HELD_OUT = 1 / 3  # of the scene's motions


@dataclass(frozen=True)
class OutsideConfig:
    per_family: int = 30
    queries: int = 30
    scenes: int = 5
    seed: int = 0
    model: str = "cues"  # what the learner reads: the three cues, the bank of BANK, or both
    prior: str = "flat"  # where a user starts: the flat prior, or the other users' posteriors
    rule: str = "mi"  # what active queries are most informative about (queries.RULES)
    generation: int = 6  # observers per family whose learned legible motion is made (0: none)


def motion_of(query) -> tuple:
    """A query's motion: its path and cues (every stop of it is the same motion)."""
    return (query.goal, query.path, query.orientation, query.aperture)


def split(pool: list, rng: np.random.Generator) -> tuple[list, list]:
    """The pool's queries of the motions kept for asking, and of those held out."""
    motions = sorted({motion_of(q) for q in pool})
    held = {motions[i] for i in rng.permutation(len(motions))[: round(HELD_OUT * len(motions))]}
    return [q for q in pool if motion_of(q) not in held], [q for q in pool if motion_of(q) in held]


def truths(observer, layout, queries: list) -> np.ndarray:
    """The observer's own answer distribution at each query's stop: (N, G + 1)."""
    out, cache = [], {}
    for q in queries:
        key = motion_of(q)
        if key not in cache:
            cache[key] = observer.distributions(layout, q.snippet)
        out.append(cache[key][q.stop_index])
    return np.array(out)


def log_loss(belief: Committee, features: np.ndarray, truth: np.ndarray) -> float:
    """Mean cross-entropy of the belief's predictive against the observer's answers."""
    predictive = belief.predictive(features)
    return float(np.mean(-np.sum(truth * np.log(predictive), axis=1)))


def observer_of(family: str, index: int, config: OutsideConfig):
    """The bench's `index`th observer of a family: outside the model's, or of its own
    (sim/observers.py's kinds, for the same figures in the family)."""
    if family in KINDS:
        return draw_observers(config.per_family, config.seed, family)[index]
    return draw_outside(config.per_family, config.seed, family)[index]


def observer_job(args) -> dict:
    """One observer: its losses after each count in AT, active and random, from the flat
    prior or (a fourth item: each member's Theta) a population prior; and a draw of each
    member's active posterior, for the other users' population prior."""
    family, index, config, *given = args
    observer = observer_of(family, index, config)
    scene_seed = config.seed * 1000 + index % config.scenes
    layout, _, paths = pools_of(scene_seed)
    members = MODELS[config.model]
    seed = config.seed * 100_000 + (FAMILIES + KINDS).index(family) * 1000 + index
    asked, held = split(build_pool(layout, paths), np.random.default_rng([seed, 21]))
    truth = truths(observer, layout, held)
    held_features = np.array([q.features for q in held])
    own = float(np.mean(-np.sum(truth * np.log(truth), axis=1)))
    out = {"family": family, "observer": observer.describe(), "own_entropy": own}
    for name, active in (("active", True), ("random", False)):
        start = Committee.from_prior(seed, members)
        if given:
            start = Committee(
                {n: ObserverBelief(given[0][n], seed + k) for k, n in enumerate(members)}
            )
        prior = prior_mean(start)
        session = QuerySession(asked, start, active, seed, rule=config.rule)
        rng = np.random.default_rng([seed, 11])  # the same answer noise in both
        losses = {0: log_loss(session.belief, held_features, truth)}
        for n in range(1, config.queries + 1):
            i = session.next_query()
            query = asked[i]
            session.record(i, observer.answer_at(layout, query.snippet, query.stop_index, rng))
            if n in AT:
                losses[n] = log_loss(session.belief, held_features, truth)
        out[name] = losses
        if active:
            out["posterior"] = posterior_rows(session.belief, seed)
            out["members"] = session.belief.model_weights
            reported = bool(given) == (config.prior == "population")  # the section's pass
            if reported and index < config.generation:
                out["generation"] = generation_of(observer, scene_seed, prior, session.belief)
    return out


def figures_of(rows: list[dict], queries: int, seed: int = 0) -> dict:
    """The section's figures over `rows` (one family's, or every family's)."""
    last = max(n for n in AT if n <= queries)
    prior = np.mean([r["active"][0] for r in rows])
    learned = np.mean([r["active"][last] for r in rows])
    own = np.mean([r["own_entropy"] for r in rows])
    out = {
        "observers": len(rows),
        "own_entropy": float(own),
        "logloss": {
            name: {str(n): float(np.mean([r[name][n] for r in rows])) for n in AT if n <= queries}
            for name in ("active", "random")
        },
        f"gap_closed_at_{last}": float((prior - learned) / max(prior - own, 1e-12)),
    }
    made = generation_figures([r["generation"] for r in rows if "generation" in r], seed)
    out.update({k: v for k, v in made.items() if k not in ("observers", "motions")})
    out["generation"] = {"observers": made["observers"], "motions": made["motions"]}
    for n in (20, 30):
        if n > queries:
            continue
        differences = np.array([r["active"][n] - r["random"][n] for r in rows])
        low, high = interval(differences, seed)
        out[f"active_minus_random_at_{n}"] = float(differences.mean())
        out[f"active_minus_random_at_{n}_ci_low"] = low
        out[f"active_minus_random_at_{n}_ci_high"] = high
    return out


def summarize(rows: list[dict], config: OutsideConfig) -> dict:
    families = {f: [r for r in rows if r["family"] == f] for f in FAMILIES}
    return {
        **figures_of(rows, config.queries, config.seed),
        "config": {
            "per_family": config.per_family,
            "queries": config.queries,
            "scenes": config.scenes,
            "seed": config.seed,
            "model": config.model,
            "rule": config.rule,
            "generation_per_family": config.generation,
            "prior": config.prior,
            "held_out": "a third of each scene's motions, every stop of each",
        },
        "families": {
            f: figures_of(rows_f, config.queries, config.seed)
            for f, rows_f in families.items()
            if rows_f
        },
        "observer_params": [r["observer"] for r in rows],  # each one's, in the rows' order
    }


def summarize_both(flat: list[dict], population: list[dict], config: OutsideConfig) -> dict:
    """The section from the population prior's rows, with the flat prior's figures beside
    (`flat`) for the comparison."""
    out = summarize(population, config)
    out["flat"] = figures_of(flat, config.queries, config.seed)
    return out


def jobs(config: OutsideConfig) -> list[tuple]:
    return [(f, i, config) for f in FAMILIES for i in range(config.per_family)]


def population_jobs(config: OutsideConfig, flat_rows: list[dict]) -> list[tuple]:
    """The same observers again, each member from the prior of every other one's posterior
    (leave one user out: none of its own answers in it)."""
    out = []
    for k, (family, index, _) in enumerate(jobs(config)):
        priors = {}
        for name, width in MODELS[config.model].items():
            others = [r["posterior"][name] for j, r in enumerate(flat_rows) if j != k]
            priors[name] = mixture(others, width, config.seed + k)
        out.append((family, index, config, priors))
    return out


def report(outside: dict) -> list[str]:
    lines = [
        f"outside the family ({outside['observers']} observers): held-out log-loss "
        f"prior {outside['logloss']['active']['0']:.3f}, learned at 30 "
        f"{outside['logloss']['active'].get('30', float('nan')):.3f}, own entropy "
        f"{outside['own_entropy']:.3f} nats; gap closed {outside.get('gap_closed_at_30', 0):.2f}"
    ]
    for n in (20, 30):
        key = f"active_minus_random_at_{n}"
        if key in outside:
            lines.append(
                f"  active - random at {n}: {outside[key]:+.3f} "
                f"[{outside[key + '_ci_low']:+.3f}, {outside[key + '_ci_high']:+.3f}]"
            )
    if "learned_minus_prior_legible_at_0_4_all" in outside:
        p = outside["p_correct_at_0_4"]
        lines.append(
            f"  legible motion, P(correct) at 40%: predictable {p['predictable']:.2f}, "
            f"prior-legible {p['prior_legible']:.2f}, learned {p['learned']:.2f} "
            f"({outside['generation']['observers']} observers)"
        )
        if "learned_minus_prior_legible_at_0_4" in outside:
            lines.append(
                f"  learned - prior-legible where that reads below 0.8 "
                f"({outside['observers_reading_prior_legible_below_0_8']} observers): "
                f"{outside['learned_minus_prior_legible_at_0_4']:+.3f} "
                f"[{outside['learned_minus_prior_legible_at_0_4_ci_low']:+.3f}, "
                f"{outside['learned_minus_prior_legible_at_0_4_ci_high']:+.3f}]; the learner "
                f"expected {outside['expected_gain_at_0_4']:+.3f} over all"
            )
        lines.append(
            f"  max C/C* {outside['max_cost_ratio']:.3f}, arm collision-free "
            f"{outside['collision_free_rate']:.2f}"
        )
    for family, f in outside["families"].items():
        lines.append(
            f"  {family:<17} gap closed {f.get('gap_closed_at_30', float('nan')):.2f}, "
            f"active - random at 30 {f.get('active_minus_random_at_30', float('nan')):+.3f}"
        )
    return lines
