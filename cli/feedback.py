"""assist feedback: a user's feedback history from the store, as a table and a PNG.

assist feedback --user alice
assist feedback --user alice --json --no-plot
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

NAME = "feedback"
HELP = "a user's feedback after each episode: how clear their motion was, and the tips"
DESCRIPTION = (
    "Every episode's feedback of USER in the store (SQLite; no services needed): t_c (the "
    "fraction of the motion before the robot's prediction was right and stayed right) under "
    "the predictor that assisted and under the default one, the legibility of the motion, how "
    "long the robot was sure of a wrong goal, and the tip. A PNG plots t_c over the episodes. "
    "The file: --db, else $ASSIST_DB, else ~/.local/share/assist/assist.db."
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--user", required=True, help="the user's name")
    parser.add_argument("--db", help="the store's SQLite file")
    parser.add_argument(
        "--plot", type=Path, help="where to write the PNG (default USER-feedback.png)"
    )
    parser.add_argument("--no-plot", action="store_true", help="write no PNG")
    parser.add_argument("--json", action="store_true", help="print the reports as JSON")


def table(reports: list[dict]) -> list[str]:
    """One line per episode, oldest first, and the tip of the latest."""
    header = (
        f"{'#':>3} {'session':<12} {'ep':>3} {'goal':<14} {'t_c':>5} {'t_c ref':>7} "
        f"{'legible':>7} {'sure wrong':>10}  tip"
    )
    lines = [header]
    for number, r in enumerate(reports, 1):
        lines.append(
            f"{number:>3} {r['session'][:12]:<12} {r['episode']:>3} {r['goal_name'][:14]:<14} "
            f"{r['live']['settled_at']:>5.2f} {r['reference']['settled_at']:>7.2f} "
            f"{r['live']['legibility']:>7.2f} {r['live']['confidently_wrong']:>10.2f}  "
            f"{r['tip_kind']}"
        )
    latest = reports[-1]
    lines += ["", f"latest: {latest['tip']}"]
    if latest["attribution"] is not None:
        lines.append(f"        {latest['attribution']['text']}")
    return lines


def plot(reports: list[dict], user: str, path: Path) -> None:
    """t_c per episode under both predictors, and the latest episode's P(true goal) strip."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import MaxNLocator

    figure, (history, strip) = plt.subplots(1, 2, figsize=(11, 4))
    episodes = range(1, len(reports) + 1)
    history.plot(episodes, [r["live"]["settled_at"] for r in reports], "o-", label="live")
    history.plot(
        episodes,
        [r["reference"]["settled_at"] for r in reports],
        "s--",
        label="reference (default weights)",
    )
    history.set(xlabel="episode", ylabel="t_c (lower is clearer)", ylim=(-0.02, 1.02))
    history.xaxis.set_major_locator(MaxNLocator(integer=True))
    history.set_title(f"{user}: when the robot knew the goal")
    history.legend()
    latest = reports[-1]
    times, p_true = latest["strip"]["times"], latest["strip"]["p_true"]
    strip.plot(times, p_true)
    if times:
        strip.axvline(latest["live"]["settled_at"] * times[-1], color="k", ls=":", label="t_c")
    strip.set(xlabel="time in the episode (s)", ylabel=f"P({latest['goal_name']})", ylim=(0, 1))
    strip.set_title(f"latest episode ({latest['tip_kind']})")
    if strip.get_legend_handles_labels()[0]:  # an empty strip has no t_c to name
        strip.legend()
    figure.tight_layout()
    figure.savefig(path, dpi=100)
    plt.close(figure)


def run(args: argparse.Namespace) -> int:
    from services.store import Store, StoreError, existing_path

    try:
        with Store(existing_path(args.db)) as store:
            if args.user not in store.users():
                print(f"assist feedback: no user {args.user!r} in {store.path}", file=sys.stderr)
                return 1
            reports = store.feedback(args.user)
    except StoreError as exc:
        print(f"assist feedback: {exc}", file=sys.stderr)
        return 1
    if args.json:
        print(json.dumps(reports))
    elif not reports:
        print(f"{args.user}: no feedback yet (it comes with episodes that end at a goal)")
    else:
        print("\n".join(table(reports)))
    sys.stdout.flush()  # the table before the note on stderr
    if reports and not args.no_plot:
        path = args.plot or Path(f"{args.user}-feedback.png")
        plot(reports, args.user, path)
        print(f"wrote {path}", file=sys.stderr)
    return 0
