"""A study's records (study/records.py) turned into its figures: fig. 2's cells (completion
time, success and preference by difficulty x correctness x mode, with n and intervals),
fig. 3's P(target) along the trials, and the tests beside them.

The model: a linear mixed model of completion time, time ~ mode * difficulty * correctness
with a random intercept per participant (statsmodels MixedLM, REML), the factors that vary
in the study's trials only. Why this one: every participant does every cell several times
(a repeated-measures design); the random intercept takes out how fast each participant is
overall, which is most of the variance between people, and the fixed effects are the
question (does the mode's effect on time depend on difficulty and correctness). Random
slopes would need more participants than a pilot has. Beside it, for each difficulty and
correctness, a paired test of the two modes' per-participant mean times (t-test, and
Wilcoxon's signed-rank test, which assumes no normality): the test a reader checks first.
Practice trials are left out of everything; a time-out counts at its limit, as in the
simulated study (`assist demo`).
"""

from __future__ import annotations

import warnings
from collections import defaultdict

import numpy as np
from scipy import stats

BOOTSTRAP = 2000
FIG3_POINTS = 21  # P(target) resampled at 0, 5, ..., 100% of each trial's motion


def analysis_trials(records, protocol) -> tuple[list[dict], list[dict]]:
    """Every non-practice teleoperation trial of the protocol's participants, and every answer."""
    trials, answers = [], []
    for participant in records.participants(protocol.name):
        pid = participant["id"]
        trials += [t for t in records.trials(pid) if not t["practice"]]
        answers += records.answers(pid)
    return trials, answers


def fig2_cells(trials: list[dict], answers: list[dict], seed: int = 0) -> dict:
    """cells.<difficulty>.<correctness>.<mode>: time_s (the mean, time-outs at the limit)
    with its 95% bootstrap interval over participants, success_rate, preference_share (of
    the participants who answered after that difficulty and correctness's block, the share
    who preferred the mode; no preference counts half to each) and n (trials)."""
    by_cell: dict = defaultdict(list)
    for t in trials:
        c = t["conditions"]
        by_cell[(c["difficulty"], c["correctness"], c["mode"])].append(t)
    shares = _preference_shares(answers)
    rng = np.random.default_rng(seed)
    cells: dict = {}
    for (difficulty, correctness, mode), cell in sorted(by_cell.items()):
        per_participant = defaultdict(list)
        for t in cell:
            per_participant[t["participant"]].append(t["time_s"])
        means = np.array([np.mean(v) for v in per_participant.values()])
        cells.setdefault(difficulty, {}).setdefault(correctness, {})[mode] = {
            "time_s": float(np.mean([t["time_s"] for t in cell])),
            "time_s_ci95": _bootstrap(means, rng),
            "success_rate": float(np.mean([t["success"] for t in cell])),
            "preference_share": shares.get((difficulty, correctness), {}).get(mode),
            "n": len(cell),
            "participants": len(per_participant),
        }
    return cells


def _preference_shares(answers: list[dict]) -> dict:
    """Per (difficulty, correctness) block: each mode's share of the preferences stated."""
    votes: dict = defaultdict(lambda: defaultdict(float))
    counts: dict = defaultdict(int)
    for a in answers:
        if a["instrument"] != "preference":
            continue
        levels, answer = a["block_levels"], a["answer"]
        key = (levels.get("difficulty"), levels.get("correctness"))  # None: varied in it
        counts[key] += 1
        for mode in answer["modes"]:
            if answer["preferred"] is None:
                votes[key][mode] += 0.5
            elif answer["preferred"] == mode:
                votes[key][mode] += 1.0
            else:
                votes[key].setdefault(mode, 0.0)
    return {key: {m: v / counts[key] for m, v in votes[key].items()} for key in counts}


def _bootstrap(values: np.ndarray, rng: np.random.Generator) -> list[float] | None:
    if len(values) < 3:
        return None
    draws = rng.choice(values, size=(BOOTSTRAP, len(values))).mean(axis=1)
    return [float(np.quantile(draws, 0.025)), float(np.quantile(draws, 0.975))]


def mixed_model(trials: list[dict]) -> dict:
    """time ~ mode * difficulty * correctness + (1 | participant), over the factors that
    vary: each term's estimate (s), standard error, p and 95% interval, with the model."""
    import pandas as pd

    frame = pd.DataFrame(
        {
            "time_s": [t["time_s"] for t in trials],
            "participant": [t["participant"] for t in trials],
            **{
                f: [t["conditions"][f] for t in trials]
                for f in ("mode", "difficulty", "correctness")
            },
        }
    )
    varying = [f for f in ("mode", "difficulty", "correctness") if frame[f].nunique() > 1]
    return _mixed(frame, "time_s", varying, "_s")


def _mixed(frame, response: str, varying: list[str], unit: str) -> dict:
    """response ~ the varying factors' full interaction + (1 | participant), by REML."""
    import statsmodels.formula.api as smf

    formula = f"{response} ~ " + (" * ".join(f"C({f})" for f in varying) or "1")
    out: dict = {
        "model": "MixedLM (statsmodels, REML): " + formula + " + (1 | participant)",
        "participants": int(frame["participant"].nunique()),
        "trials": len(frame),
    }
    if out["participants"] < 2:
        return {**out, "terms": None, "why": "a mixed model needs two participants or more"}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # convergence chatter; `converged` says it
        try:
            fit = smf.mixedlm(formula, frame, groups=frame["participant"]).fit(reml=True)
        except np.linalg.LinAlgError as exc:  # e.g. a response every participant shares
            return {**out, "terms": None, "why": f"the model cannot be fitted: {exc}"}
    interval = fit.conf_int()
    out["terms"] = {
        name: {
            "estimate": float(fit.fe_params[name]),
            "se": float(fit.bse_fe[name]),
            "p": float(fit.pvalues[name]),
            "ci95": [float(interval.loc[name, 0]), float(interval.loc[name, 1])],
        }
        for name in fit.fe_params.index
    }
    out[f"participant_sd{unit}"] = float(np.sqrt(max(0.0, float(fit.cov_re.iloc[0, 0]))))
    out[f"residual_sd{unit}"] = float(np.sqrt(fit.scale))
    out["converged"] = bool(fit.converged)
    return out


def paired_tests(trials: list[dict]) -> dict:
    """Per difficulty and correctness with two modes: the per-participant mean times, first
    mode minus second, a paired t-test and Wilcoxon's signed-rank test."""
    means: dict = defaultdict(lambda: defaultdict(list))
    for t in trials:
        c = t["conditions"]
        means[(c["difficulty"], c["correctness"])][(t["participant"], c["mode"])].append(
            t["time_s"]
        )
    out: dict = {}
    for (difficulty, correctness), cell in sorted(means.items()):
        modes = sorted({m for _, m in cell})
        if len(modes) != 2:
            continue
        a, b = modes
        people = sorted({p for p, _ in cell if (p, a) in cell and (p, b) in cell})
        diff = np.array([np.mean(cell[(p, a)]) - np.mean(cell[(p, b)]) for p in people])
        entry = {"difference": f"{a} - {b}", "n": len(people), "mean_s": None}
        if len(people) >= 2:
            entry["mean_s"] = float(diff.mean())
            entry["t_test_p"] = _finite(stats.ttest_rel(diff, np.zeros_like(diff)).pvalue)
            entry["wilcoxon_p"] = (
                _finite(stats.wilcoxon(diff).pvalue) if np.any(diff != 0) else None
            )
        out.setdefault(difficulty, {})[correctness] = entry
    return out


def _finite(value) -> float | None:
    value = float(value)
    return value if np.isfinite(value) else None


def fig3(trials: list[dict]) -> dict:
    """P(target) along each trial, resampled at FIG3_POINTS fractions of its motion and
    averaged per correctness and mode: the robot's belief in what the participant wanted."""
    curves: dict = defaultdict(list)
    for t in trials:
        p = np.asarray(t["p_target"], dtype=float)
        if len(p) < 2:
            continue
        at = np.linspace(0.0, 1.0, FIG3_POINTS)
        curves[(t["conditions"]["correctness"], t["conditions"]["mode"])].append(
            np.interp(at, np.linspace(0.0, 1.0, len(p)), p)
        )
    out: dict = {"fraction": np.linspace(0.0, 1.0, FIG3_POINTS).round(3).tolist()}
    for (correctness, mode), rows in sorted(curves.items()):
        out.setdefault(correctness, {})[mode] = {
            "p_target": np.mean(rows, axis=0).round(4).tolist(),
            "n": len(rows),
        }
    return out


ARMS = {"on": "with", "off": "without"}  # feedback level -> the training study's arm


def training_figures(trials: list[dict], participants: list[dict], protocol, seed: int = 0):
    """The training study's figures (None where the protocol is no such study): each
    participant's mean t_c (under the default weights, the goal-learner's report) on the
    first phase (the pre-test) and the last (the post-test, on the same probe tasks); per arm
    the mean over its participants (`probe_tc.<pre|post>.<with|without>`), the reduction
    1 - post / pre over the same participants, and the with-feedback reduction minus the
    without, with its 95% bootstrap interval (participants resampled within each arm)."""
    if "feedback" not in protocol.factors or len(protocol.phases) < 2:
        return None
    pre, post = protocol.phases[0], protocol.phases[-1]
    if pre.seeds != post.seeds:
        return None
    arm_of = {p["id"]: ARMS[p["group_levels"]["feedback"]] for p in participants}
    means: dict = defaultdict(lambda: defaultdict(list))
    for t in trials:
        if t["tc"] is not None and t["phase"] in (pre.name, post.name):
            means[t["participant"]][t["phase"]].append(t["tc"])
    pairs: dict = {"with": [], "without": []}
    for pid, phases in means.items():
        if phases[pre.name] and phases[post.name]:
            pairs[arm_of[pid]].append((np.mean(phases[pre.name]), np.mean(phases[post.name])))
    arrays = {arm: np.array(v).reshape(-1, 2) for arm, v in pairs.items()}
    out = {
        "probe_tc": {
            phase: {arm: _mean_or_none(a[:, i]) for arm, a in arrays.items()}
            for i, phase in enumerate(("pre", "post"))
        },
        "reduction": {arm: _reduction(a) for arm, a in arrays.items()},
        "participants_per_arm": {arm: len(a) for arm, a in arrays.items()},
    }
    with_, without = out["reduction"]["with"], out["reduction"]["without"]
    out["reduction_diff"] = None if None in (with_, without) else with_ - without
    out["reduction_diff_ci_low"] = out["reduction_diff_ci_high"] = None
    if min(len(a) for a in arrays.values()) >= 3:
        rng = np.random.default_rng(seed)
        draws = []
        for _ in range(BOOTSTRAP):
            resampled = {a: v[rng.integers(len(v), size=len(v))] for a, v in arrays.items()}
            w, wo = _reduction(resampled["with"]), _reduction(resampled["without"])
            if w is not None and wo is not None:
                draws.append(w - wo)
        out["reduction_diff_ci_low"] = float(np.quantile(draws, 0.025))
        out["reduction_diff_ci_high"] = float(np.quantile(draws, 0.975))
    return out


def _mean_or_none(values: np.ndarray) -> float | None:
    return float(values.mean()) if len(values) else None


def _reduction(pairs: np.ndarray) -> float | None:
    """1 - mean(post) / mean(pre) over the same participants."""
    if not len(pairs) or pairs[:, 0].mean() <= 0:
        return None
    return float(1.0 - pairs[:, 1].mean() / pairs[:, 0].mean())


LEGIBILITY_POINTS = 21  # P(correct) at 0, 5, ..., 100% of each probe motion
AT = 0.4  # of the motion: the figure `assist bench legibility` reports too


def legibility_figures(trials: list[dict], seed: int = 0) -> dict | None:
    """The legibility study's figures from its probe trials (None: it has none): per motion,
    P(correct) by each fraction of the motion (the answer was the target and pressed by
    then; "not sure" is never correct), with n and participants, at AT its 95% bootstrap
    interval over participants' means; the paired test of legible minus predictable at AT
    (per-participant means: t-test and Wilcoxon); and a mixed model of the same 0/1 outcome,
    correct by AT ~ motion + (1 | participant): a linear probability model, chosen over a
    logistic GLMM because its estimate reads directly as the difference in P(correct) and
    statsmodels fits it by REML without sampling (with a pilot's dozen participants the two
    agree in sign; its standard errors are the rougher)."""
    import pandas as pd

    probes = [t for t in trials if t.get("task") == "probe"]
    if not probes:
        return None
    at = np.linspace(0.0, 1.0, LEGIBILITY_POINTS)

    def correct_by(t: dict, fraction: float) -> bool:
        return bool(t["success"]) and t["time_s"] <= fraction * t["duration_s"] + 1e-9

    rng = np.random.default_rng(seed)
    by_motion: dict = defaultdict(list)
    for t in probes:
        by_motion[t["conditions"]["motion"]].append(t)
    curves: dict = {}
    per_participant: dict = {}
    for motion, rows in sorted(by_motion.items()):
        people: dict = defaultdict(list)
        for t in rows:
            people[t["participant"]].append(correct_by(t, AT))
        per_participant[motion] = {p: float(np.mean(v)) for p, v in people.items()}
        curves[motion] = {
            "curve": [float(np.mean([correct_by(t, f) for t in rows])) for f in at],
            "at_0_4": float(np.mean([correct_by(t, AT) for t in rows])),
            "at_0_4_ci95": _bootstrap(np.array(list(per_participant[motion].values())), rng),
            "not_sure_share": float(np.mean([t["outcome"] == "not_sure" for t in rows])),
            "n": len(rows),
            "participants": len(people),
        }
    out: dict = {"fraction": at.round(3).tolist(), "p_correct": curves}
    if {"legible", "predictable"} <= per_participant.keys():
        a, b = per_participant["legible"], per_participant["predictable"]
        people = sorted(a.keys() & b.keys())
        diff = np.array([a[p] - b[p] for p in people])
        paired = {"difference": "legible - predictable", "n": len(people), "mean": None}
        if len(people) >= 2:
            paired["mean"] = float(diff.mean())
            paired["t_test_p"] = (
                _finite(stats.ttest_rel(diff, np.zeros_like(diff)).pvalue)
                if np.any(diff != diff[0])
                else None
            )
            paired["wilcoxon_p"] = (
                _finite(stats.wilcoxon(diff).pvalue) if np.any(diff != 0) else None
            )
        out["paired_at_0_4"] = paired
    frame = pd.DataFrame(
        {
            "correct": [float(correct_by(t, AT)) for t in probes],
            "motion": [t["conditions"]["motion"] for t in probes],
            "participant": [t["participant"] for t in probes],
        }
    )
    varying = ["motion"] if frame["motion"].nunique() > 1 else []
    out["mixed_model"] = _mixed(frame, "correct", varying, "")
    return out


def guess_figures(trials: list[dict]) -> dict | None:
    """What the guess phases gave the learner: its trials and the answers per participant
    (None: the study has no guess phase)."""
    guesses = [t for t in trials if t.get("task") == "guess"]
    if not guesses:
        return None
    answers: dict = defaultdict(int)
    for t in guesses:
        answers[t["participant"]] += t["answers"] or 0
    return {
        "trials": len(guesses),
        "answers_per_participant": float(np.mean(list(answers.values()))),
        "participants": len(answers),
    }
