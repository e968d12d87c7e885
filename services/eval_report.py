"""What `assist eval` writes: a table for the terminal, and in a folder eval.json (the whole
evaluation, docs/eval.md), curves.csv (accuracy against the fraction of the motion seen, or
against the stop for observer models), two PNGs per user and report.html linking them."""

from __future__ import annotations

import csv
import html
import json
import re
import zlib
from pathlib import Path

from learners.evaluation import BINS

EVAL_JSON = "eval.json"
CURVES_CSV = "curves.csv"
REPORT_HTML = "report.html"


def eval_text(body: dict) -> str:
    """eval.json's bytes: the same evaluation, the same text."""
    return json.dumps(body, indent=1, allow_nan=False) + "\n"


def slug(user: str) -> str:
    """A file-name-safe form of a user's name (a checksum where characters were replaced,
    so two names never share a file)."""
    safe = re.sub(r"[^A-Za-z0-9_.-]", "_", user)[:60]
    return safe if safe == user else f"{safe}-{zlib.crc32(user.encode()):08x}"


def _fmt(value, spec: str = ".3f") -> str:
    return "-" if value is None else format(value, spec)


def _gain(comparisons: list[dict], a: str, b: str) -> str:
    for c in comparisons:
        if c["a"] == a and c["b"] == b and c["mean"] is not None:
            return f"{c['mean']:+.3f} [{c['low']:+.3f}, {c['high']:+.3f}]"
    return "-"


def table(body: dict) -> list[str]:
    """Per user: one line per predictor, then the recommendation."""
    lines = []
    goal = body["kind"] == "goal"
    for user, result in body["users"].items():
        counts = result["demos"] if goal else result["guesses"]
        lines.append(
            f"{user} ({body['kind']} models, {body['split']}): "
            + ", ".join(f"{k} {v}" for k, v in counts.items())
        )
        if goal:
            lines.append(
                f"  {'predictor':<10} {'demos':>5} {'log P':>8} {'acc':>6} {'t_c':>6} "
                f"{'brier':>6} {'ECE':>6}  {'log P gain over default [95%]':<32} served"
            )
            for name, a in result["aggregates"].items():
                if not a["episodes"]:
                    continue
                gain = "" if name == "default" else _gain(result["comparisons"], name, "default")
                served = result["served"].get(name, "")
                lines.append(
                    f"  {name:<10} {a['episodes']:>5} {_fmt(a['mean_log_p']):>8} "
                    f"{_fmt(a['accuracy']):>6} {_fmt(a['settled_at']):>6} "
                    f"{_fmt(a['brier']):>6} {_fmt(a['calibration_error']):>6}  {gain:<32} "
                    f"{served}".rstrip()
                )
        else:
            lines.append(
                f"  {'predictor':<10} {'guesses':>7} {'log-loss':>9} {'acc':>6} {'ECE':>6}  "
                f"{'log-loss below the prior [95%]'}"
            )
            for name, a in result["aggregates"].items():
                if not a["guesses"]:
                    continue
                gain = "" if name == "prior" else _gain(result["comparisons"], "prior", name)
                lines.append(
                    f"  {name:<10} {a['guesses']:>7} {_fmt(a['log_loss']):>9} "
                    f"{_fmt(a['accuracy']):>6} {_fmt(a['calibration_error']):>6}  {gain}"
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
}


def _look(name: str, versions: list[str]) -> dict:
    """Baselines in greys, versions from light to dark in order, `learned` in red."""
    if name == "learned":
        return {"color": "tab:red", "lw": 2.5}
    if name in versions:
        from matplotlib import colormaps

        share = (versions.index(name) + 1) / (len(versions) + 1)
        return {"color": colormaps["viridis"](1.0 - share), "lw": 1.3}
    return {**BASELINE_LOOKS.get(name, {"color": "0.5"}), "lw": 1.5}


def _plot(body: dict, user: str, result: dict, out: Path) -> list[str]:
    """Accuracy against the fraction seen (the stop) per predictor, and each version's gain
    over the baseline with its interval."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    goal = body["kind"] == "goal"
    key, baseline = ("accuracy_by_seen", "default") if goal else ("accuracy_by_stop", "prior")
    names = []
    versions = [n for n in result["aggregates"] if n.startswith("v")]
    fig, ax = plt.subplots(figsize=(6, 4))
    centers = [(b + 0.5) / BINS for b in range(BINS)]
    for name, a in result["aggregates"].items():
        values = a.get(key)
        if not values:
            continue
        ax.plot(
            centers,
            [float("nan") if v is None else v for v in values],
            label=name,
            **_look(name, versions),
        )
    ax.set_xlabel("fraction of the motion seen" if goal else "stop (fraction of the motion)")
    ax.set_ylabel("top-1 accuracy")
    ax.set_ylim(0, 1.02)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, ncol=2)
    ax.set_title(f"{user}: {body['kind']} models ({body['split']})")
    fig.tight_layout()
    accuracy = f"accuracy-{slug(user)}.png"
    fig.savefig(out / accuracy, dpi=110)
    plt.close(fig)
    names.append(accuracy)

    fig, ax = plt.subplots(figsize=(6, 3.5))
    # goal comparisons are (version - baseline); observer ones (baseline - version) in loss
    if goal:
        shown = [(c["a"], c) for c in result["comparisons"] if c["b"] == baseline]
    else:
        shown = [(c["b"], c) for c in result["comparisons"] if c["a"] == baseline]
    shown = [(label, c) for label, c in shown if c["mean"] is not None]
    for x, (_, c) in enumerate(shown):
        ax.errorbar(
            x, c["mean"], yerr=[[c["mean"] - c["low"]], [c["high"] - c["mean"]]], fmt="o", capsize=4
        )
    ax.axhline(0, color="0.4", lw=1)
    ax.set_xticks(range(len(shown)), [label for label, _ in shown], rotation=45, fontsize=8)
    ax.set_ylabel("mean log P(goal) gain over default" if goal else "log-loss below the prior")
    ax.set_title(f"{user}: per-episode gain, 95% bootstrap interval")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    gains = f"loglik-{slug(user)}.png"
    fig.savefig(out / gains, dpi=110)
    plt.close(fig)
    names.append(gains)
    return names


def write(body: dict, out: Path, lines: list[str]) -> list[Path]:
    """eval.json, curves.csv, the PNGs and report.html under `out`; returns what was written."""
    out.mkdir(parents=True, exist_ok=True)
    written = [out / EVAL_JSON, out / CURVES_CSV]
    written[0].write_text(eval_text(body))
    with open(written[1], "w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(["user", "predictor", "bin", "center", "accuracy"])
        writer.writerows(_curves(body))
    figures = {}
    for user, result in body["users"].items():
        figures[user] = _plot(body, user, result, out)
        written += [out / name for name in figures[user]]
    parts = [
        "<!doctype html><html><head><meta charset='utf-8'>",
        f"<title>assist eval: {html.escape(body['kind'])} models</title>",
        "<style>body{font-family:sans-serif;max-width:60em;margin:auto}"
        "pre{background:#f4f4f4;padding:1em;overflow-x:auto}</style></head><body>",
        f"<h1>assist eval: {html.escape(body['kind'])} models, {html.escape(body['split'])}</h1>",
        f"<p>The whole evaluation: <a href='{EVAL_JSON}'>{EVAL_JSON}</a>; the curves: "
        f"<a href='{CURVES_CSV}'>{CURVES_CSV}</a>. What each figure means: docs/eval.md.</p>",
        f"<pre>{html.escape(chr(10).join(lines))}</pre>",
    ]
    for user, names in figures.items():
        parts.append(f"<h2>{html.escape(user)}</h2>")
        parts += [f"<p><img src='{name}' alt='{html.escape(name)}'></p>" for name in names]
    parts.append("</body></html>\n")
    (out / REPORT_HTML).write_text("\n".join(parts))
    written.append(out / REPORT_HTML)
    return written
