"""What `assist eval` writes: a table for the terminal, and in a folder of its own per run
(OUT/<timestamp>, OUT/latest pointing at the newest complete one) eval.json (the whole
evaluation, docs/eval.md), curves.csv (accuracy against the fraction of the motion seen, or
against the stop for observer models), up to two PNGs per user and report.html, a page a
researcher reads: the store, date and commit, a legend, and per user a summary, the
comparisons and the plots, with n beside every figure."""

from __future__ import annotations

import csv
import html
import json
import os
import re
import shutil
import subprocess
import zlib
from datetime import datetime
from pathlib import Path

from learners.evaluation import BINS
from services.evaluate import LEARNED, MIN_INTERVAL, SERVED

EVAL_JSON = "eval.json"
CURVES_CSV = "curves.csv"
REPORT_HTML = "report.html"
LATEST = "latest"
ROOT = Path(__file__).resolve().parents[1]
NO_INTERVAL = f"n<{MIN_INTERVAL}"


def eval_text(body: dict) -> str:
    """eval.json's bytes: the same evaluation, the same text."""
    return json.dumps(body, indent=1, allow_nan=False) + "\n"


def slug(user: str) -> str:
    """A file-name-safe form of a user's name (a checksum where characters were replaced,
    so two names never share a file)."""
    safe = re.sub(r"[^A-Za-z0-9_.-]", "_", user)[:60]
    return safe if safe == user else f"{safe}-{zlib.crc32(user.encode()):08x}"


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


def scored(body: dict, result: dict) -> int:
    """How many demos (rejected ones included) or guesses a user's evaluation scored."""
    if body["kind"] == "goal":
        return result["demos"]["scored"] + result["demos"]["rejected"]
    return result["guesses"]["scored"]


def nothing_scored(body: dict, user: str) -> str:
    """The one line for a user with nothing scored, saying why."""
    if body["kind"] == "observer":
        return f"{user}: no observer guesses"
    counts = body["users"][user]["demos"]
    why = ", ".join(f"{k} {v}" for k, v in counts.items() if v and k != "stored")
    return f"{user}: no demos to score ({counts['stored']} stored{', ' + why if why else ''})"


def _fmt(value, spec: str = ".3f") -> str:
    return "-" if value is None else format(value, spec)


def _comparison(comparisons: list[dict], a: str, b: str) -> dict | None:
    return next((c for c in comparisons if c["a"] == a and c["b"] == b), None)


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
                gains = [_comparison(result["comparisons"], name, b) for b in ("default", SERVED)]
                row = (
                    f"  {name:<10} {a['episodes']:>4} {_fmt(a.get('mean_log_p')):>7} "
                    f"{_fmt(a.get('accuracy')):>6} {_fmt(a.get('settled_at')):>6} "
                    f"{_fmt(a.get('brier')):>6} {_fmt(a.get('calibration_error')):>6}  "
                )
                row += "".join(f"{gain_text(c) if c else '':<25} " for c in gains)
                if rejected:
                    c = _comparison(result["rejected_comparisons"], name, SERVED)
                    row += (
                        f"{r['episodes']:>5} {_fmt(r.get('mean_log_p')):>9} "
                        f"{gain_text(c) if c else '':<25} "
                    )
                lines.append((row + result["served"].get(name, "")).rstrip())
        else:
            lines.append(
                f"  {'predictor':<10} {'n':>4} {'log-loss':>9} {'acc':>6} {'ECE':>6}  "
                f"{'log-loss below the prior [95%]'}"
            )
            for name, a in result["aggregates"].items():
                if not a["guesses"]:
                    continue
                c = _comparison(result["comparisons"], "prior", name)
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
            (f"over {b}", [(n, _comparison(comparisons, n, b)) for n in names])
            for b in ("default", SERVED)
        ]
    else:
        names = [n for n in aggregates if n.startswith("v")]
        wanted = [("below the prior", [(n, _comparison(comparisons, "prior", n)) for n in names])]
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


GOAL_TERMS = (
    ("n", "the demos a predictor scored (a comparison: the demos both scored)"),
    (
        "log P",
        "the mean over a demo's ticks of log P(the goal the user reached), then over "
        "demos; 0 is certainty, higher is better",
    ),
    ("acc", "the fraction of ticks whose most probable goal was the true one"),
    (
        "t_c",
        "the fraction of the motion before the true goal was on top for good (lower: "
        "the robot knew sooner)",
    ),
    ("Brier", "the mean over ticks of the squared error of the whole belief (lower is better)"),
    (
        "ECE",
        "expected calibration error: how far the top goal's probability was from how "
        "often it was right, over 10 confidence bins (lower is better)",
    ),
    (
        "gain",
        "the mean per-demo difference in log P, predictor minus the one named, with "
        f"its 95% paired bootstrap interval; {NO_INTERVAL}: too few demos for an interval",
    ),
    (
        "default, straight",
        "the default weights (path length) along the scene's clear "
        "routes, and along straight lines (what a new user is served)",
    ),
    (
        "uniform, nearest",
        "1/G throughout; the goal nearest the hand, without the evidence "
        "of where it has been going",
    ),
    ("v1, v2, ...", "the user's model versions, each on the demos it had not seen"),
    ("learned", "each demo under the newest version before it: what learning online gave"),
    (
        "served",
        "each demo under the predictor the user actually got (what the version live "
        "during it served); the gain over it is the gain the user would have seen",
    ),
    (
        "rejected",
        "the demos the rejection rule dropped (the robot led while sure of a wrong goal), "
        "scored by every predictor in columns of their own: which demos are dropped depends "
        "on what was served, so leaving them out would favour it",
    ),
    (
        "serves",
        "what a version serves while current: learned, default_routes or "
        "default_straight (the goal-learner serves the one the evidence favours)",
    ),
)
OBSERVER_TERMS = (
    ("n", "the guesses a predictor scored"),
    (
        "log-loss",
        "minus the log-probability of the user's answer (a press when sure: every "
        "checkpoint's 'not sure', then the press); lower is better",
    ),
    ("acc", "whether the most probable answer was the user's"),
    ("ECE", "expected calibration error of the top answer's probability (10 bins)"),
    (
        "below the prior",
        "the mean per-guess log-loss of the prior minus the version's, "
        f"with its 95% paired bootstrap interval; {NO_INTERVAL}: too few guesses for one",
    ),
    ("prior, uniform", "the belief before any guess, from the user's seed; 1/(G + 1)"),
    ("v1, v2, ...", "the user's observer versions, each on the guesses made after it"),
)
SPLIT_TERMS = (
    ("prequential", "a version scores the demos stored after the one it learned from"),
    ("holdout:F", "the last fraction F of the demos, scored by the versions made before them"),
)
STYLE = (
    "body{font-family:sans-serif;max-width:64em;margin:1em auto;padding:0 1em;color:#222}"
    "table{border-collapse:collapse;margin:.5em 0 1em;font-size:90%}"
    "th,td{border:1px solid #ccc;padding:.2em .5em;text-align:right}"
    "th:first-child,td:first-child{text-align:left}th{background:#f0f0f0}"
    "dt{font-weight:bold;float:left;clear:left;width:9em}dd{margin:0 0 .3em 10em}"
    ".meta{color:#555}.note{color:#777;font-size:90%}img{max-width:100%}"
)


def _cell(value, spec: str = ".3f") -> str:
    return "—" if value is None else format(value, spec)


def _row(cells: list[str], head: bool = False) -> str:
    tag = "th" if head else "td"
    return "<tr>" + "".join(f"<{tag}>{c}</{tag}>" for c in cells) + "</tr>"


def _gain_cell(c: dict | None) -> str:
    if c is None or c["mean"] is None:
        return "—"
    if c["low"] is None:
        why = html.escape(f"no interval: {NO_INTERVAL}")
        return f"{c['mean']:+.3f} <span class='note'>n={c['episodes']}, {why}</span>"
    return (
        f"{c['mean']:+.3f} [{c['low']:+.3f}, {c['high']:+.3f}] "
        f"<span class='note'>n={c['episodes']}</span>"
    )


def _user_html(body: dict, user: str, result: dict, figures: list[str]) -> list[str]:
    """A user's section: a summary (counts, the recommendation, each predictor's figures),
    the comparisons and the plots."""
    e = html.escape
    anchor = f"user-{slug(user)}"
    parts = [f"<section id='{anchor}'><h2>{e(user)}</h2>"]
    if not scored(body, result):
        return [*parts, f"<p>{e(nothing_scored(body, user))}.</p></section>"]
    goal = body["kind"] == "goal"
    counts = result["demos"] if goal else result["guesses"]
    pick = result["recommendation"]
    chosen = f"v{pick['version']}" if pick["version"] else "none"
    current = f"v{pick['current']}" if pick["current"] else "none"
    parts += [
        "<h3>Summary</h3>",
        f"<p>{'demos' if goal else 'guesses'}: "
        + ", ".join(f"{e(k)} {v}" for k, v in counts.items())
        + f".<br>Recommended: <b>{chosen}</b> (current: {current}): {e(pick['reason'])}.</p>",
        "<table>",
    ]
    rejected = goal and result["demos"]["rejected"] > 0  # then scored in columns of their own
    if goal:
        head = ["predictor", "n", "log P", "acc", "t_c", "Brier", "ECE"]
        head += ["rejected n", "rejected log P", "rejected: gain over served"] if rejected else []
        head.append("serves")
        keys = ("mean_log_p", "accuracy", "settled_at", "brier", "calibration_error")
    else:
        head = ["predictor", "n", "log-loss", "acc", "ECE"]
        keys = ("log_loss", "accuracy", "calibration_error")
    count = "episodes" if goal else "guesses"
    parts.append(_row(head, head=True))
    for name, a in result["aggregates"].items():
        r = result["rejected"][name] if rejected else {"episodes": 0}
        if not (a[count] or r["episodes"]):
            continue
        cells = [e(name), str(a[count]), *(_cell(a.get(k)) for k in keys)]
        if rejected:
            c = _comparison(result["rejected_comparisons"], name, SERVED)
            cells += [str(r["episodes"]), _cell(r.get("mean_log_p")), _gain_cell(c)]
        if goal:
            cells.append(e(result["served"].get(name, "")))
        parts.append(_row(cells))
    parts.append("</table>")
    if rejected:
        parts.append(
            f"<p class='note'>{result['demos']['rejected']} demos the rejection rule dropped "
            "are scored in columns of their own (eval.json: <code>rejected</code>, "
            "<code>rejected_comparisons</code>); the other columns are the demos kept.</p>"
        )
    parts.append("<h3>Comparisons</h3>")
    if goal:
        # the gains over the default and over what was served first, side by side
        against = sorted([*body["baselines"], SERVED], key=lambda b: b not in ("default", SERVED))
        compared = [n for n in result["aggregates"] if n.startswith("v") or n in (LEARNED, SERVED)]
        label = "log P gain over"
    else:
        against = list(body["baselines"])
        compared = [n for n in result["aggregates"] if n.startswith("v")]
        label = "log-loss below"
    rows = []
    for name in compared:
        if goal:
            found = [_comparison(result["comparisons"], name, b) for b in against]
        else:
            found = [_comparison(result["comparisons"], b, name) for b in against]
        if any(c is not None and c["mean"] is not None for c in found):
            rows.append(_row([e(name), *(_gain_cell(c) for c in found)]))
    if rows:
        parts += [
            "<table>",
            _row(["predictor", *(f"{label} {e(b)}" for b in against)], head=True),
            *rows,
            "</table>",
        ]
    else:
        parts.append("<p>No version scored a demo it had not seen: nothing to compare.</p>")
    parts.append("<h3>Plots</h3>")
    parts += [f"<p><img src='{e(name)}' alt='{e(name)}'></p>" for name in figures]
    if not figures:
        parts.append("<p>Nothing to plot.</p>")
    parts.append("</section>")
    return parts


def report_html(body: dict, figures: dict[str, list[str]], context: dict) -> str:
    """report.html: headed, self-contained (plain CSS, images beside it), with the store,
    date and commit it was made from and a legend of every figure."""
    e = html.escape
    kind, split = body["kind"], body["split"]
    terms = (*(GOAL_TERMS if kind == "goal" else OBSERVER_TERMS), *SPLIT_TERMS)
    users = list(body["users"])
    parts = [
        "<!doctype html><html lang='en'><head><meta charset='utf-8'>",
        f"<title>assist eval: {e(kind)} models</title><style>{STYLE}</style></head><body>",
        f"<h1>assist eval: {e(kind)} models, {e(split)}</h1>",
        f"<p class='meta'>store: <code>{e(context['store'])}</code><br>"
        f"evaluated: {e(context['date'])}, commit {e(context['commit'])}<br>"
        f"split {e(split)}, baselines {e(', '.join(body['baselines']))}, "
        f"bootstrap seed {body['seed']}, stride {body['stride']}</p>",
        "<p>Users: "
        + ", ".join(f"<a href='#user-{slug(u)}'>{e(u)}</a>" for u in users)
        + f". The whole evaluation: <a href='{EVAL_JSON}'>{EVAL_JSON}</a>; the accuracy "
        f"curves: <a href='{CURVES_CSV}'>{CURVES_CSV}</a> (docs/eval.md).</p>",
        "<h2>Legend</h2><dl>",
        *(f"<dt>{e(term)}</dt><dd>{e(text)}</dd>" for term, text in terms),
        "</dl>",
    ]
    for user in users:
        parts += _user_html(body, user, body["users"][user], figures.get(user, []))
    parts.append("</body></html>\n")
    return "\n".join(parts)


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
