"""report.html, the page `assist eval` writes beside eval.json (services/eval_report.py): the
store, date and commit, a legend of every figure, and per user a summary, the comparisons
and the plots, with n beside every figure."""

from __future__ import annotations

import html

from services.eval_goal import LEARNED, SERVED
from services.eval_results import (
    CURVES_CSV,
    EVAL_JSON,
    NO_INTERVAL,
    comparison,
    nothing_scored,
    scored,
    slug,
)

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
            c = comparison(result["rejected_comparisons"], name, SERVED)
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
            found = [comparison(result["comparisons"], name, b) for b in against]
        else:
            found = [comparison(result["comparisons"], b, name) for b in against]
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
