"""What the demo shows a person: a table on the terminal and PNG figures.

fig3: P(true goal) along one trajectory, right and wrong time-points marked (the abstract's
      fig. 3), beside the hand's path seen from above among the scene's objects, coloured
      the same way.
fig2: completion time by arbitration mode, difficulty and condition, with 95% intervals,
      n and time-outs (the abstract's fig. 2).
p_comparison: each user's time with the optimised P against the straight-line P's; the
      paired ratio's mean (with a bootstrap interval) and median, which one long episode
      can pull apart, and the pairs where either failed drawn apart, counted.
"""

from __future__ import annotations

import textwrap
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from sim.episode import Trace
from sim.study import COMPARED_POLICIES, MIN_INTERVAL, StudyResult, paired_ratios

RIGHT, WRONG = "#2ca02c", "#d62728"
TARGETS_DOC = "docs/demo.md, section Targets"
CONDITIONS_CAPTION = (
    "right: the user heads for their goal from the start.  wrong: they head for another "
    "object first and change their mind 45% of the way there, so the robot's early belief "
    "points at the wrong goal.  robot_wrong: they head for their goal, and the robot is made "
    "wrong on purpose, its belief biased toward another object for the first 60% of the way "
    "(as the original study did it for people).  Bars: the mean over n episodes, with its "
    "95% interval; an episode that timed out counts as 40 s, and x k marks k time-outs."
)
CONDITION_LABELS = {  # the conditions as a plot's axis says them
    "right": "right prediction",
    "wrong": "user changes mind",
    "robot_wrong": "robot made wrong",
}
FIGURES = {  # figure name -> file name in a run folder
    "fig2_completion_time": "fig2_time.png",
    "fig2_effort": "fig2_effort.png",
    "fig3_prediction": "fig3_prediction.png",
    "p_comparison": "p_comparison.png",
}


def plots(summary: dict, result, out: Path) -> dict[str, str]:
    """Every figure the summary has the data for, written under `out`: name -> path."""
    written = {
        "fig2_completion_time": plot_completion_times(
            summary, out / FIGURES["fig2_completion_time"]
        ),
        "fig2_effort": plot_effort(summary, out / FIGURES["fig2_effort"]),
    }
    if result.trace is not None:
        path = out / FIGURES["fig3_prediction"]
        written["fig3_prediction"] = plot_prediction_trace(result.trace, path, trace_title(result))
    if "p_comparison" in summary:
        written["p_comparison"] = plot_p_comparison(
            summary["p_comparison"], out / FIGURES["p_comparison"]
        )
    return {name: str(path) for name, path in written.items()}


def trace_title(result: StudyResult) -> str:
    """Which episode fig. 3 shows, in words: its task, user, condition and arbitration."""
    r = next(r for r in result.records if r.result.trace is result.trace)
    return (
        f"{r.difficulty} task, {r.strategy} user, {r.condition} prediction, "
        f"arbitration {r.mode}, {r.policy} P"
    )


def _ratio_text(stats: dict) -> str:
    """`mean 1.162 [0.95, 1.40], median 0.963 (n=14)`, no interval under MIN_INTERVAL."""
    if stats["mean_ratio"] is None:
        return "no pair both completed"
    ci = stats["ratio_ci"]
    interval = f" [{ci[0]:.3f}, {ci[1]:.3f}]" if ci else f" (n<{MIN_INTERVAL}: no interval)"
    return (
        f"mean {stats['mean_ratio']:.3f}{interval}, median {stats['median_ratio']:.3f} "
        f"(n={stats['ratio_n']})"
    )


def format_table(summary: dict) -> str:
    header = (
        f"{'difficulty':<10} {'strategy':<8} {'condition':<11} {'mode':<11} "
        f"{'n':>3} {'success':>8} {'time_s':>7} {'correct':>8} {'settled':>8} "
        f"{'input_m':>7} {'idle_s':>6} {'disagree':>8} {'robot':>6}"
    )
    lines = [header, "-" * len(header)]
    for c in summary["cells"]:
        if not c["n"]:
            continue
        lines.append(
            f"{c['difficulty']:<10} {c['strategy']:<8} {c['condition']:<11} {c['mode']:<11} "
            f"{c['n']:>3} {c['success_rate']:>8.2f} {c['time_s']:>7.2f} "
            f"{c['frac_correct']:>8.2f} {c['settled_at']:>8.2f} "
            f"{c['input_integral']:>7.3f} {c['idle_s']:>6.2f} {c['disagreement_rad']:>8.3f} "
            f"{c['robot_share']:>6.2f}"
        )
    lines.append("")
    lines.append("correct: fraction of time-points at which the predicted goal is the true goal")
    lines.append("settled: fraction of the motion after which the prediction is right for good")
    lines.append(
        "input_m: the integral of |user input| dt; idle_s: time without input away from a "
        "goal; disagree: mean angle (rad) between input and command; robot: the robot's "
        "share of the command's motion"
    )
    lines.append("")
    for name, t in summary["targets"].items():
        verdict = "met" if t["met"] else f"NOT met (why: {TARGETS_DOC})"
        lines.append(f"target {name:<36} {t['value']:.3f}  {verdict}")
    return "\n".join(lines)


def format_check(check: dict) -> str:
    """The segment run again through the services: the same episodes, or which differed."""
    head = (
        f"\nthrough the services: {check['same']} of {check['episodes']} episodes "
        f"({check['sessions']} sessions) the same as in process"
    )
    lines = [head if not check["different"] else head + "  <- NOT the same:"]
    for d in check["different"]:
        lines.append(f"  {' '.join(map(str, d['cell']))}: expected {d['expected']}, got {d['got']}")
    return "\n".join(lines)


def format_p_comparison(comparison: dict) -> str:
    """The straight-line P against the optimised one, a line per difficulty and P."""
    lines = [
        "",
        f"P on tasks with an obstacle ({comparison['scenes']} scenes each, aggressive "
        "assistance, every strategy):",
        f"  {'difficulty':<10} {'P':<10} {'n':>3} {'success':>8} {'time_s':>7}",
    ]
    ratios = []
    for difficulty, cell in comparison.items():
        if not isinstance(cell, dict):
            continue
        for mode in COMPARED_POLICIES:
            c = cell[mode]
            time_s = f"{c['time_s_mean']:>7.2f}" if c["time_s_mean"] is not None else f"{'-':>7}"
            lines.append(
                f"  {difficulty:<10} {mode:<10} {c['episodes']:>3} {c['success_rate']:>8.2f} "
                f"{time_s}"
            )
        stats = paired_ratios(cell["pairs"])
        text = f"  {difficulty:<10} {_ratio_text(stats)}"
        if stats["failed_pairs"]:
            failed = stats["failed_pairs"]
            text += f"; {failed} pair{'s' if failed > 1 else ''} with a failure left out"
        ratios.append(text)
    lines += [
        "  time ratio optimised / straight per user, over the pairs both completed "
        "[95% interval of the mean]:",
        *ratios,
    ]
    return "\n".join(lines)


def _boxes(ax, trace: Trace) -> None:
    """The scene from above (y to the left, x away from the robot): every object's
    footprint, named, the goal bold; the walls; the hand's start."""
    from matplotlib.patches import Polygon

    scene = trace.scene
    for k, obj in enumerate(scene.objects):
        goal = k == trace.goal
        corners = _footprint(obj.box)
        ax.add_patch(
            Polygon(corners[:, ::-1], closed=True, fc=obj.box.color, ec="k", lw=2 if goal else 0.5)
        )
        label = f"{obj.name} (goal)" if goal else obj.name
        ax.annotate(
            label,
            (obj.box.center[1], obj.box.center[0]),
            xytext=(0, 9),
            textcoords="offset points",
            ha="center",
            fontsize=8,
            fontweight="bold" if goal else "normal",
        )
    for box in (*scene.obstacles, *scene.unreachable):
        corners = _footprint(box)
        ax.add_patch(Polygon(corners[:, ::-1], closed=True, fc="0.75", ec="0.4", lw=0.5))
    start = scene.start_position
    ax.plot(start[1], start[0], marker="^", color="k", ms=8, ls="none", label="start")


def _footprint(box) -> np.ndarray:
    u, v = box.axes()
    hx, hy = box.half_extents[:2]
    signs = ((1, 1), (-1, 1), (-1, -1), (1, -1))
    return np.array([box.center[:2] + a * hx * u[:2] + b * hy * v[:2] for a, b in signs])


def plot_prediction_trace(trace: Trace, path: Path, cell: str) -> Path:
    """fig. 3 of the episode `cell` names; the whole figure saved (no label cut off)."""
    fig, (top, belief) = plt.subplots(1, 2, figsize=(11, 4.8))
    colors = np.where(trace.correct, RIGHT, WRONG)
    _boxes(top, trace)
    top.plot(trace.position[:, 1], trace.position[:, 0], color="0.7", lw=1, zorder=1)
    top.scatter(trace.position[::5, 1], trace.position[::5, 0], c=colors[::5], s=9, zorder=2)
    top.set_xlabel("y (m)")
    top.set_ylabel("x (m), away from the robot")
    top.set_title("the hand's path from above, among the objects")
    top.invert_xaxis()
    top.set_aspect("equal", adjustable="datalim")
    top.margins(0.12)  # room for the names above the objects at the edge
    top.autoscale_view()
    top.legend(loc="lower right", fontsize=8)
    belief.plot(trace.time, trace.p_true, color="0.3", lw=1)
    belief.scatter(trace.time[::5], trace.p_true[::5], c=colors[::5], s=9)
    belief.set_ylim(0, 1)
    belief.set_xlabel("time (s)")
    belief.set_ylabel("P(true goal | user input so far)")
    belief.set_title("goal prediction: green right (argmax = goal), red wrong")
    fig.suptitle(f"fig. 3: {cell}")
    fig.tight_layout()
    fig.savefig(path, dpi=120, bbox_inches="tight")
    plt.close(fig)
    return path


def plot_completion_times(summary: dict, path: Path) -> Path:
    arbitration = summary["arbitration"]
    modes = summary["config"]["modes"]
    groups = [(d, c) for d in arbitration for c in arbitration[d] if arbitration[d][c]]
    fig, ax = plt.subplots(figsize=(max(10, 1.9 * len(groups)), 5.2))
    width = 0.8 / max(1, len(modes))
    x = np.arange(len(groups))
    for i, mode in enumerate(modes):
        cells = [arbitration[d][c].get(mode, {}) for d, c in groups]
        values = [cell.get("time_s", np.nan) for cell in cells]
        errors = [cell.get("time_s_ci95") or 0.0 for cell in cells]
        where = x + (i - (len(modes) - 1) / 2) * width
        ax.bar(where, values, width, yerr=errors, capsize=3, label=mode)
        for spot, value, error, cell in zip(where, values, errors, cells, strict=True):
            note = f"n={cell.get('n', 0)}"
            if cell.get("timeouts"):
                note += f"\nx {cell['timeouts']}"
            ax.annotate(
                note,
                (spot, value + error),
                xytext=(0, 2),
                textcoords="offset points",
                ha="center",
                va="bottom",
                fontsize=7,
            )
    ax.set_xticks(x, [f"{d} task\n{CONDITION_LABELS.get(c, c)}" for d, c in groups])
    ax.set_ylabel("mean completion time (s)")
    ax.set_title("completion time by arbitration mode (the abstract's fig. 2)")
    ax.legend(title="arbitration")
    ax.margins(y=0.15)
    fig.text(0.01, 0.01, textwrap.fill(CONDITIONS_CAPTION, 150), fontsize=7.5, va="bottom")
    fig.tight_layout(rect=(0, 0.08, 1, 1))
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


EFFORT_PANELS = (
    ("input_integral", "user input, integral of |u| dt (m)"),
    ("idle_s", "idle away from a goal (s)"),
    ("robot_share", "robot's share of the motion"),
)


def plot_effort(summary: dict, path: Path) -> Path:
    """Fig. 2's cells again, for what each mode cost the user and how much the robot did:
    the figures besides time that users' preferences hinge on."""
    arbitration = summary["arbitration"]
    modes = summary["config"]["modes"]
    groups = [(d, c) for d in arbitration for c in arbitration[d] if arbitration[d][c]]
    fig, axes = plt.subplots(1, len(EFFORT_PANELS), figsize=(15, 4.6))
    width = 0.8 / max(1, len(modes))
    x = np.arange(len(groups))
    for ax, (name, label) in zip(axes, EFFORT_PANELS, strict=True):
        for i, mode in enumerate(modes):
            values = [arbitration[d][c].get(mode, {}).get(name, np.nan) for d, c in groups]
            ax.bar(x + (i - (len(modes) - 1) / 2) * width, values, width, label=mode)
        ax.set_xticks(x, [f"{d}\n{c}" for d, c in groups])
        ax.set_title(label, fontsize=10)
        ax.grid(axis="y", alpha=0.3)
    axes[0].legend(title="arbitration", fontsize=8)
    fig.suptitle("effort and authority by arbitration mode (means over the cell's episodes)")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def plot_p_comparison(comparison: dict, path: Path) -> Path:
    """Each user's completion time with the optimised P against the straight-line P's, one
    panel per kind of task: below the diagonal the optimised P was faster. The mean paired
    ratio is a line through the origin, its bootstrap interval a shaded wedge, the median a
    dotted line; a pair where either failed has no time to place, so it is drawn in a band
    beyond the completed times (at the top: the optimised P failed; at the right: the
    straight one), counted, and the axes are scaled to the completed pairs alone."""
    kinds = [k for k, cell in comparison.items() if isinstance(cell, dict)]
    fig, axes = plt.subplots(1, len(kinds), figsize=(5.4 * len(kinds), 5.2), squeeze=False)
    for ax, kind in zip(axes[0], kinds, strict=True):
        pairs = comparison[kind]["pairs"]
        stats = paired_ratios(pairs)
        straight = np.array([p["straight_s"] for p in pairs])
        optimised = np.array([p["optimised_s"] for p in pairs])
        s_ok = np.array([p["straight_success"] for p in pairs], dtype=bool)
        o_ok = np.array([p["optimised_success"] for p in pairs], dtype=bool)
        both = s_ok & o_ok
        done = [*straight[s_ok], *optimised[o_ok]]
        top = max(10.0, max(done, default=0.0) * 1.08)
        band = top * 1.06  # where a failure goes: beyond every completed time
        line = np.array([0.0, top])
        ax.plot(line, line, color="0.6", lw=1, zorder=1)
        if stats["ratio_ci"] is not None:
            low, high = stats["ratio_ci"]
            ax.fill_between(line, low * line, high * line, color=RIGHT, alpha=0.12, lw=0)
        if stats["mean_ratio"] is not None:
            mean, median = stats["mean_ratio"], stats["median_ratio"]
            ax.plot(line, mean * line, color=RIGHT, lw=1.2, label=f"mean ratio {mean:.3f}")
            ax.plot(line, median * line, color=RIGHT, lw=1.2, ls=":", label=f"median {median:.3f}")
        ax.scatter(
            straight[both],
            optimised[both],
            color=RIGHT,
            s=28,
            zorder=3,
            label=f"both done (n={int(both.sum())})",
        )
        failed = ~both
        if failed.any():
            x = np.where(s_ok, straight, band)[failed]
            y = np.where(o_ok, optimised, band)[failed]
            counts = stats["failed"]
            ax.scatter(
                x,
                y,
                color=WRONG,
                marker="x",
                s=40,
                zorder=3,
                clip_on=False,
                label=f"failed: optimised {counts['optimised']} (top), "
                f"straight {counts['straight']} (right)",
            )
            ax.axhline(top, color=WRONG, lw=0.6, ls="--")
            ax.axvline(top, color=WRONG, lw=0.6, ls="--")
        ax.set_xlim(0, band * 1.03)
        ax.set_ylim(0, band * 1.03)
        ax.set_aspect("equal")
        ax.set_xlabel("straight-line P: completion time (s)")
        ax.set_ylabel("optimised P: completion time (s)")
        ax.set_title(f"{kind} scenes: {len(pairs)} users\nratio {_ratio_text(stats)}", fontsize=9)
        ax.legend(loc="lower right", fontsize=7)
    fig.suptitle(
        "The robot's P: the same users with each (aggressive assistance); a failure is drawn "
        "beyond the dashed lines",
        fontsize=10,
    )
    fig.tight_layout()
    fig.savefig(path, dpi=120, bbox_inches="tight")
    plt.close(fig)
    return path
