"""What the demo shows a person: a table on the terminal and two PNG figures.

fig3: P(true goal) along one trajectory, right and wrong time-points marked (the abstract's
      fig. 3), beside the hand's path seen from above, coloured the same way.
fig2: completion time by arbitration mode, difficulty and right/wrong prediction (fig. 2).
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from sim.episode import Trace

RIGHT, WRONG = "#2ca02c", "#d62728"


def format_table(summary: dict) -> str:
    header = (
        f"{'difficulty':<10} {'strategy':<8} {'condition':<9} {'mode':<11} "
        f"{'n':>3} {'success':>8} {'time_s':>7} {'correct':>8} {'settled':>8}"
    )
    lines = [header, "-" * len(header)]
    for c in summary["cells"]:
        if not c["n"]:
            continue
        lines.append(
            f"{c['difficulty']:<10} {c['strategy']:<8} {c['condition']:<9} {c['mode']:<11} "
            f"{c['n']:>3} {c['success_rate']:>8.2f} {c['time_s']:>7.2f} "
            f"{c['frac_correct']:>8.2f} {c['settled_at']:>8.2f}"
        )
    lines.append("")
    lines.append("correct: fraction of time-points at which the predicted goal is the true goal")
    lines.append("settled: fraction of the motion after which the prediction is right for good")
    lines.append("")
    for name, t in summary["targets"].items():
        lines.append(f"target {name:<36} {t['value']:.3f}  {'met' if t['met'] else 'NOT met'}")
    return "\n".join(lines)


def format_p_comparison(comparison: dict) -> str:
    """The straight-line P against the optimised one, a line per difficulty and P."""
    lines = [
        "",
        f"P on tasks with an obstacle ({comparison['scenes']} scenes each, aggressive "
        "assistance, every strategy):",
        f"  {'difficulty':<10} {'P':<10} {'n':>3} {'success':>8} {'time_s':>7} "
        f"{'paired':>7} {'median':>7}",
    ]
    for difficulty, cell in comparison.items():
        if not isinstance(cell, dict):
            continue
        ratio, median = cell["time_ratio_optimised/straight"], cell["time_ratio_median"]
        for mode in ("straight", "optimised"):
            c = cell[mode]
            time_s = f"{c['time_s_mean']:>7.2f}" if c["time_s_mean"] is not None else f"{'-':>7}"
            paired = ""
            if mode == "optimised" and ratio is not None:
                paired = f"{ratio:>7.3f} {median:>7.3f}"
            lines.append(
                f"  {difficulty:<10} {mode:<10} {c['episodes']:>3} {c['success_rate']:>8.2f} "
                f"{time_s} {paired}"
            )
    lines.append(
        "  paired, median: time ratio optimised / straight over the episodes both completed"
    )
    return "\n".join(lines)


def plot_prediction_trace(trace: Trace, path: Path) -> Path:
    fig, (top, belief) = plt.subplots(1, 2, figsize=(11, 4.2))
    colors = np.where(trace.correct, RIGHT, WRONG)
    top.plot(trace.position[:, 1], trace.position[:, 0], color="0.7", lw=1, zorder=1)
    top.scatter(trace.position[::5, 1], trace.position[::5, 0], c=colors[::5], s=9, zorder=2)
    top.set_xlabel("y (m)")
    top.set_ylabel("x (m), away from the robot")
    top.set_title("hand path from above")
    top.invert_xaxis()
    top.set_aspect("equal", adjustable="datalim")
    belief.plot(trace.time, trace.p_true, color="0.3", lw=1)
    belief.scatter(trace.time[::5], trace.p_true[::5], c=colors[::5], s=9)
    belief.set_ylim(0, 1)
    belief.set_xlabel("time (s)")
    belief.set_ylabel("P(true goal | user input so far)")
    belief.set_title("goal prediction: green right, red wrong")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def plot_completion_times(summary: dict, path: Path) -> Path:
    arbitration = summary["arbitration"]
    modes = summary["config"]["modes"]
    groups = [(d, c) for d in arbitration for c in arbitration[d] if arbitration[d][c]]
    fig, ax = plt.subplots(figsize=(9, 4.2))
    width = 0.8 / max(1, len(modes))
    x = np.arange(len(groups))
    for i, mode in enumerate(modes):
        values = [arbitration[d][c].get(mode, {}).get("time_s", np.nan) for d, c in groups]
        ax.bar(x + (i - (len(modes) - 1) / 2) * width, values, width, label=mode)
    ax.set_xticks(x, [f"{d}\n{c} prediction" for d, c in groups])
    ax.set_ylabel("mean completion time (s)")
    ax.set_title("completion time by arbitration mode")
    ax.legend(title="arbitration")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path
