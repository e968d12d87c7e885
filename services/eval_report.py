"""What `assist eval` writes: a table for the terminal, and in a folder of its own per run
(OUT/<timestamp>, OUT/latest pointing at the newest complete one) eval.json (the whole
evaluation, docs/eval.md), curves.csv (accuracy against the fraction of the motion seen, or
against the stop for observer models), up to two PNGs per user and report.html, the page a
researcher reads (services/eval_html.py)."""

from __future__ import annotations

import csv
import json
import os
import shutil
import subprocess
from datetime import datetime
from pathlib import Path

from learners.intent.evaluation import BINS
from services.eval_goal import LEARNED, SERVED
from services.eval_html import report_html
from services.eval_results import (
    CURVES_CSV,
    EVAL_JSON,
    NO_INTERVAL,
    comparison,
    nothing_scored,
    scored,
    slug,
)

REPORT_HTML = "report.html"
LATEST = "latest"
ROOT = Path(__file__).resolve().parents[1]


def eval_text(body: dict) -> str:
    """eval.json's bytes: the same evaluation, the same text."""
    return json.dumps(body, indent=1, allow_nan=False) + "\n"


def project_commit() -> str:
    """The code's commit (`git rev-parse --short HEAD` in the project), else "unknown": a
    report says what made it."""
    try:
        out = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"],
            cwd=ROOT,
            capture_output=True,
            text=True,
            timeout=10,
        )
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return out.stdout.strip() if out.returncode == 0 and out.stdout.strip() else "unknown"


def _fmt(value, spec: str = ".3f") -> str:
    return "-" if value is None else format(value, spec)


def gain_text(c: dict | None) -> str:
    """`+0.120 [+0.010, +0.230]`; the mean alone and `(n<3)` where there is no interval."""
    if c is None or c["mean"] is None:
        return "-"
    if c["low"] is None:
        return f"{c['mean']:+.3f} ({NO_INTERVAL})"
    return f"{c['mean']:+.3f} [{c['low']:+.3f}, {c['high']:+.3f}]"


def table(body: dict) -> list[str]:
    """Per user: one line per predictor with its n, then the recommendation; a user with
    nothing scored is one line."""
    lines = []
    goal = body["kind"] == "goal"
    for user, result in body["users"].items():
        if not scored(body, result):
            lines.append(nothing_scored(body, user))
            continue
        counts = result["demos"] if goal else result["guesses"]
        lines.append(
            f"{user} ({body['kind']} models, {body['split']}): "
            + ", ".join(f"{k} {v}" for k, v in counts.items())
        )
        if goal:
            rejected = result["demos"]["rejected"] > 0  # then scored in columns of their own
            apart = f"{'rej n':>5} {'rej log P':>9} {'rej gain over served':<25} "
            lines.append(
                f"  {'predictor':<10} {'n':>4} {'log P':>7} {'acc':>6} {'t_c':>6} "
                f"{'brier':>6} {'ECE':>6}  {'gain over default [95%]':<25} "
                f"{'gain over served [95%]':<25} {apart if rejected else ''}serves"
            )
            for name, a in result["aggregates"].items():
                r = result["rejected"][name] if rejected else {"episodes": 0}
                if not (a["episodes"] or r["episodes"]):
                    continue
                gains = [comparison(result["comparisons"], name, b) for b in ("default", SERVED)]
                row = (
                    f"  {name:<10} {a['episodes']:>4} {_fmt(a.get('mean_log_p')):>7} "
                    f"{_fmt(a.get('accuracy')):>6} {_fmt(a.get('settled_at')):>6} "
                    f"{_fmt(a.get('brier')):>6} {_fmt(a.get('calibration_error')):>6}  "
                )
                row += "".join(f"{gain_text(c) if c else '':<25} " for c in gains)
                if rejected:
                    c = comparison(result["rejected_comparisons"], name, SERVED)
                    row += (
                        f"{r['episodes']:>5} {_fmt(r.get('mean_log_p')):>9} "
                        f"{gain_text(c) if c else '':<25} "
                    )
                lines.append((row + result["served"].get(name, "")).rstrip())
            lines.append(
                f"  {'assisted by':<24} {'demos':>5} {'input m':>8} {'idle s':>7} "
                f"{'disagree rad':>12} {'robot share':>11}"
            )
            for mode, e in result.get("effort", {}).items():
                lines.append(
                    f"  {mode:<24} {e['demos']:>5} {e['input_integral']:>8.3f} "
                    f"{e['idle_s']:>7.2f} {e['disagreement_rad']:>12.3f} {e['robot_share']:>11.3f}"
                )
        else:
            lines.append(
                f"  {'predictor':<10} {'n':>4} {'log-loss':>9} {'acc':>6} {'ECE':>6}  "
                f"{'log-loss below the prior [95%]'}"
            )
            for name, a in result["aggregates"].items():
                if not a["guesses"]:
                    continue
                c = comparison(result["comparisons"], "prior", name)
                below = gain_text(c) if c else ""
                lines.append(
                    f"  {name:<10} {a['guesses']:>4} {_fmt(a['log_loss']):>9} "
                    f"{_fmt(a['accuracy']):>6} {_fmt(a['calibration_error']):>6}  {below}".rstrip()
                )
        pick = result["recommendation"]
        lines.append(
            f"  recommended: {'v' + str(pick['version']) if pick['version'] else 'none'} "
            f"(current: {'v' + str(pick['current']) if pick['current'] else 'none'}): "
            f"{pick['reason']}"
        )
    return lines


def _curves(body: dict) -> list[list]:
    rows = []
    key = "accuracy_by_seen" if body["kind"] == "goal" else "accuracy_by_stop"
    for user, result in body["users"].items():
        for name, a in result["aggregates"].items():
            for b, value in enumerate(a.get(key) or []):
                rows.append([user, name, b, round((b + 0.5) / BINS, 3), value])
    return rows


BASELINE_LOOKS = {
    "default": {"color": "black", "ls": "--"},
    "straight": {"color": "0.45", "ls": "-."},
    "uniform": {"color": "0.7", "ls": ":"},
    "nearest": {"color": "0.6", "ls": "--"},
    "prior": {"color": "black", "ls": "--"},
    SERVED: {"color": "tab:orange", "ls": "-"},
}


def _look(name: str, versions: list[str]) -> dict:
    """Baselines in greys, versions from light to dark in order, `learned` in red, what was
    served in orange."""
    if name == LEARNED:
        return {"color": "tab:red", "lw": 2.5}
    if name in versions:
        from matplotlib import colormaps

        share = (versions.index(name) + 1) / (len(versions) + 1)
        return {"color": colormaps["viridis"](1.0 - share), "lw": 1.3}
    return {**BASELINE_LOOKS.get(name, {"color": "0.5"}), "lw": 1.5}


def _legend(ax, **options) -> None:
    """A legend where something is labelled (else matplotlib warns, and shows an empty box)."""
    if ax.get_legend_handles_labels()[0]:
        ax.legend(**options)


def _gain_series(body: dict, result: dict) -> list[tuple[str, list[tuple[str, dict]]]]:
    """What the gain plot shows: per series, its label and (predictor, comparison) for each
    predictor compared that has a mean. Goal models: the gain over `default` and over what
    was served; observer models: the log-loss below the prior."""
    aggregates, comparisons = result["aggregates"], result["comparisons"]
    if body["kind"] == "goal":
        names = [n for n in aggregates if n.startswith("v") or n == LEARNED]
        wanted = [
            (f"over {b}", [(n, comparison(comparisons, n, b)) for n in names])
            for b in ("default", SERVED)
        ]
    else:
        names = [n for n in aggregates if n.startswith("v")]
        wanted = [("below the prior", [(n, comparison(comparisons, "prior", n)) for n in names])]
    series = []
    for label, pairs in wanted:
        shown = [(n, c) for n, c in pairs if c is not None and c["mean"] is not None]
        if shown:
            series.append((label, shown))
    return series


def _plot(body: dict, user: str, result: dict, out: Path) -> list[str]:
    """Accuracy against the fraction seen (the stop) per predictor, n in the legend; and each
    version's gain with its interval (none, and a hollow marker, where n < MIN_INTERVAL).
    Only the figures that have something to show."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    goal = body["kind"] == "goal"
    key, count = ("accuracy_by_seen", "episodes") if goal else ("accuracy_by_stop", "guesses")
    names = []
    versions = [n for n in result["aggregates"] if n.startswith("v")]
    curves = {n: a for n, a in result["aggregates"].items() if a.get(count) and a.get(key)}
    if curves:
        fig, ax = plt.subplots(figsize=(6.4, 4.2))
        centers = [(b + 0.5) / BINS for b in range(BINS)]
        for name, a in curves.items():
            ax.plot(
                centers,
                [float("nan") if v is None else v for v in a[key]],
                label=f"{name} (n={a[count]})",
                **_look(name, versions),
            )
        ax.set_xlabel("fraction of the motion seen" if goal else "stop (fraction of the motion)")
        ax.set_ylabel("top-1 accuracy")
        ax.set_ylim(0, 1.02)
        ax.grid(alpha=0.3)
        _legend(ax, fontsize=7, ncol=2)
        ax.set_title(f"{user}: {body['kind']} models ({body['split']})")
        fig.tight_layout()
        names.append(f"accuracy-{slug(user)}.png")
        fig.savefig(out / names[-1], dpi=110)
        plt.close(fig)

    series = _gain_series(body, result)
    if series:
        predictors = list(dict.fromkeys(n for _, pairs in series for n, _ in pairs))
        ns = {p: [] for p in predictors}
        fig, ax = plt.subplots(figsize=(6.4, 3.8))
        width = 0.3 if len(series) > 1 else 0.0
        for k, (label, pairs) in enumerate(series):
            color = ("black", "tab:orange")[k]
            shift = (k - (len(series) - 1) / 2) * width
            for i, (name, c) in enumerate(pairs):
                ns[name].append(c["episodes"])
                x, mean = predictors.index(name) + shift, c["mean"]
                tag = label if i == 0 else None
                if c["low"] is None:  # no interval from so few: a hollow point, said why
                    ax.plot(x, mean, "o", mfc="white", color=color, label=tag)
                    ax.annotate(
                        NO_INTERVAL,
                        (x, mean),
                        xytext=(4, 0),
                        textcoords="offset points",
                        fontsize=7,
                        va="center",
                    )
                else:
                    bar = [[mean - c["low"]], [c["high"] - mean]]
                    ax.errorbar(x, mean, yerr=bar, fmt="o", color=color, capsize=4, label=tag)
        ax.axhline(0, color="0.4", lw=1)
        ticks = [f"{p}\nn={'/'.join(str(n) for n in dict.fromkeys(ns[p]))}" for p in predictors]
        ax.set_xticks(range(len(predictors)), ticks, fontsize=8)
        ax.set_ylabel("mean log P(goal) gain" if goal else "log-loss below the prior")
        ax.set_title(f"{user}: per-{'demo' if goal else 'guess'} gain, 95% bootstrap interval")
        ax.grid(alpha=0.3)
        _legend(ax, fontsize=8)
        fig.tight_layout()
        names.append(f"loglik-{slug(user)}.png")
        fig.savefig(out / names[-1], dpi=110)
        plt.close(fig)
    return names


def write(body: dict, out: Path, context: dict) -> list[Path]:
    """eval.json, curves.csv, the PNGs and report.html under `out`; returns what was
    written. `context`: the store, date and commit the page names."""
    out.mkdir(parents=True, exist_ok=True)
    written = [out / EVAL_JSON, out / CURVES_CSV]
    written[0].write_text(eval_text(body))
    with open(written[1], "w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(["user", "predictor", "bin", "center", "accuracy"])
        writer.writerows(_curves(body))
    figures = {}
    for user, result in body["users"].items():
        if scored(body, result):
            figures[user] = _plot(body, user, result, out)
            written += [out / name for name in figures[user]]
    (out / REPORT_HTML).write_text(report_html(body, figures, context))
    written.append(out / REPORT_HTML)
    return written


def write_run(body: dict, base: Path, context: dict, now: datetime | None = None) -> Path:
    """A new folder base/<timestamp> (-2, -3, ... when taken) holding the run's files, and
    base/latest pointing at it. The files are written under a hidden name first and the
    folder renamed when whole, so an interrupted run leaves no half-written folder and
    `latest` where it was; a `latest` that is no link is left alone."""
    base.mkdir(parents=True, exist_ok=True)
    stamp = (now or datetime.now()).strftime("%Y%m%d-%H%M%S")
    partial = base / f".{stamp}-{os.getpid()}.partial"
    shutil.rmtree(partial, ignore_errors=True)  # a crashed run's, by a pid used again
    partial.mkdir()
    try:
        write(body, partial, context)
        name, n = stamp, 1
        while (base / name).exists() or (base / name).is_symlink():
            n += 1
            name = f"{stamp}-{n}"
        partial.rename(base / name)
    except BaseException:
        shutil.rmtree(partial, ignore_errors=True)
        raise
    latest = base / LATEST
    if latest.is_symlink() or not latest.exists():
        link = base / f".{LATEST}-{os.getpid()}"
        link.unlink(missing_ok=True)
        link.symlink_to(name, target_is_directory=True)
        link.replace(latest)
    return base / name
