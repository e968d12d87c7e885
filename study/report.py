"""A study's analysis as one JSON-ready dict, a table and fig. 2's plot."""

from __future__ import annotations

import textwrap
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from study.analyze import (
    analysis_trials,
    fig2_cells,
    fig3,
    guess_figures,
    legibility_figures,
    mixed_model,
    paired_tests,
    training_figures,
)


def analysis(records, protocol) -> dict:
    """Every figure the records of `protocol` give (see docs/study.md for each key)."""
    trials, answers = analysis_trials(records, protocol)
    teleop = [
        t
        for t in trials
        if (t.get("task") or "teleop") == "teleop" and (t["ticks"] or t["outcome"] != "no_input")
    ]
    participants = records.participants(protocol.name)
    summary = {
        "protocol": protocol.name,
        "participants": len(participants),
        "trials": len(teleop) + sum(t.get("task") in ("guess", "probe") for t in trials),
    }
    if teleop:
        summary["cells"] = fig2_cells(teleop, answers)
        summary["tests"] = {"mixed_model": mixed_model(teleop), "paired": paired_tests(teleop)}
        summary["fig3"] = fig3(teleop)
    training = training_figures(teleop, participants, protocol)
    if training is not None:
        summary.update(training)
    for name, figures in (
        ("guesses", guess_figures(trials)),
        ("legibility", legibility_figures(trials)),
    ):
        if figures is not None:
            summary[name] = figures
    return summary


def format_table(summary: dict) -> str:
    lines = _teleop_table(summary) if "cells" in summary else []
    if "guesses" in summary:
        g = summary["guesses"]
        lines += [
            "",
            f"guess phases: {g['trials']} trials, {g['answers_per_participant']:.1f} answers "
            f"per participant ({g['participants']})",
        ]
    if "legibility" in summary:
        legibility = summary["legibility"]
        lines += ["", f"{'probe motion':<14} {'n':>4} {'P(correct) at 40%':>18} {'ci95':>15}"]
        for motion, c in legibility["p_correct"].items():
            ci = c["at_0_4_ci95"]
            shown = f"[{ci[0]:.2f}, {ci[1]:.2f}]" if ci else "n<3"
            lines.append(f"{motion:<14} {c['n']:>4} {c['at_0_4']:>18.3f} {shown:>15}")
        paired = legibility.get("paired_at_0_4")
        if paired and paired["mean"] is not None:
            lines.append(
                f"paired at 40%: {paired['difference']} {paired['mean']:+.3f} over "
                f"{paired['n']} participants, t-test p={_p(paired.get('t_test_p'))}, "
                f"Wilcoxon p={_p(paired.get('wilcoxon_p'))}"
            )
        model = legibility["mixed_model"]
        lines.append(model["model"])
        for name, term in (model.get("terms") or {}).items():
            lines.append(
                f"  {name:<40} {term['estimate']:+7.3f}  [{term['ci95'][0]:+.3f}, "
                f"{term['ci95'][1]:+.3f}]  p={term['p']:.3g}"
            )
    return "\n".join(lines).strip("\n")


def _teleop_table(summary: dict) -> list[str]:
    header = (
        f"{'difficulty':<10} {'correctness':<11} {'mode':<12} {'n':>4} {'time_s':>7} "
        f"{'ci95':>15} {'success':>8} {'preferred':>9}"
    )
    lines = [header, "-" * len(header)]
    for difficulty, by_correctness in summary["cells"].items():
        for correctness, by_mode in by_correctness.items():
            for mode, cell in by_mode.items():
                ci = cell["time_s_ci95"]
                shown = f"[{ci[0]:.2f}, {ci[1]:.2f}]" if ci else "n<3"
                share = cell["preference_share"]
                lines.append(
                    f"{difficulty:<10} {correctness:<11} {mode:<12} {cell['n']:>4} "
                    f"{cell['time_s']:>7.2f} {shown:>15} {cell['success_rate']:>8.2f} "
                    f"{'-' if share is None else f'{share:.2f}':>9}"
                )
    model = summary["tests"]["mixed_model"]
    lines += ["", model["model"]]
    for name, term in (model.get("terms") or {}).items():
        lines.append(
            f"  {name:<58} {term['estimate']:+7.2f} s  [{term['ci95'][0]:+.2f}, "
            f"{term['ci95'][1]:+.2f}]  p={term['p']:.3g}"
        )
    for difficulty, by_correctness in summary["tests"]["paired"].items():
        for correctness, test in by_correctness.items():
            if test["mean_s"] is not None:
                lines.append(
                    f"paired {difficulty}/{correctness}: {test['difference']} "
                    f"{test['mean_s']:+.2f} s over {test['n']} participants, "
                    f"t-test p={_p(test.get('t_test_p'))}, Wilcoxon p={_p(test.get('wilcoxon_p'))}"
                )
    return lines


def _p(value) -> str:
    return "-" if value is None else f"{value:.3g}"


def plot_fig2(summary: dict, path: Path) -> Path:
    """Completion time by mode in each difficulty x correctness group (means over trials,
    intervals over participants, n above each bar), and the share preferring each mode."""
    cells = summary["cells"]
    groups = [(d, c) for d in cells for c in cells[d]]
    modes = sorted({m for d, c in groups for m in cells[d][c]})
    fig, (times, prefer) = plt.subplots(1, 2, figsize=(13, 4.8), width_ratios=(3, 2))
    width = 0.8 / max(1, len(modes))
    x = np.arange(len(groups))
    for i, mode in enumerate(modes):
        where = x + (i - (len(modes) - 1) / 2) * width
        got = [cells[d][c].get(mode, {}) for d, c in groups]
        values = np.array([g.get("time_s", np.nan) for g in got])
        low = [
            v - g["time_s_ci95"][0] if g.get("time_s_ci95") else 0.0
            for v, g in zip(values, got, strict=True)
        ]
        high = [
            g["time_s_ci95"][1] - v if g.get("time_s_ci95") else 0.0
            for v, g in zip(values, got, strict=True)
        ]
        times.bar(where, values, width, yerr=[low, high], capsize=3, label=mode)
        for spot, value, extra, g in zip(where, values, high, got, strict=True):
            times.annotate(
                f"n={g.get('n', 0)}",
                (spot, value + extra),
                xytext=(0, 2),
                textcoords="offset points",
                ha="center",
                fontsize=7,
            )
        shares = [g.get("preference_share") for g in got]
        prefer.bar(where, [np.nan if s is None else s for s in shares], width, label=mode)
    labels = [f"{d}\n{c}" for d, c in groups]
    times.set_xticks(x, labels)
    times.set_ylabel("mean completion time (s)")
    times.set_title("completion time by mode")
    times.legend(title="mode")
    times.margins(y=0.15)
    prefer.set_xticks(x, labels)
    prefer.set_ylim(0, 1)
    prefer.set_ylabel("share of participants preferring it")
    prefer.set_title("preference after each block")
    caption = (
        f"{summary['participants']} participants, {summary['trials']} trials (practice left "
        "out; a time-out counts at its limit). Intervals: 95% bootstrap over participants' means."
    )
    fig.text(0.01, 0.01, textwrap.fill(caption, 160), fontsize=7.5, va="bottom")
    fig.suptitle(f"study {summary['protocol']}: the abstract's fig. 2")
    fig.tight_layout(rect=(0, 0.05, 1, 1))
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def plot_fig3(summary: dict, path: Path) -> Path:
    """P(target) as the robot acted on it along the trials (0-100% of each one's motion),
    averaged per correctness and mode: where the robot was made wrong, how long its belief
    stayed off the participant's goal, under each mode."""
    curves = summary["fig3"]
    at = np.array(curves["fraction"]) * 100
    conditions = [c for c in curves if c != "fraction"]
    fig, axes = plt.subplots(
        1, len(conditions), figsize=(5.5 * len(conditions), 4.2), squeeze=False, sharey=True
    )
    for ax, condition in zip(axes[0], conditions, strict=True):
        for mode, curve in curves[condition].items():
            ax.plot(at, curve["p_target"], label=f"{mode} (n={curve['n']})")
        ax.set_title(f"prediction {condition}")
        ax.set_xlabel("% of the trial's motion")
        ax.set_ylim(0, 1)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    axes[0][0].set_ylabel("P(target), mean over trials")
    fig.suptitle(f"study {summary['protocol']}: the abstract's fig. 3, aggregated")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def plot_legibility(summary: dict, path: Path) -> Path:
    """P(correct) along the probe motions, per motion: the share of probes answered with
    the target and pressed by each point of the motion."""
    figures = summary["legibility"]
    at = np.array(figures["fraction"]) * 100
    fig, ax = plt.subplots(figsize=(6.5, 4.2))
    for motion, c in figures["p_correct"].items():
        ax.plot(at, c["curve"], label=f"{motion} (n={c['n']}, {c['participants']} participants)")
    ax.axvline(40, color="0.6", lw=0.8, ls="--")
    ax.set_xlabel("% of the probe motion")
    ax.set_ylabel("P(correct answer pressed by then)")
    ax.set_ylim(0, 1)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(f"study {summary['protocol']}: reading the robot's motion")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path
