"""assist eval: how well each stored model version predicts what its user did next.

assist eval --db assist.db --user alice
assist eval --db assist.db --versions 0,3,latest --split holdout:0.2 --out eval
assist eval --db assist.db --kind observer --user alice
assist eval --db assist.db --user alice --apply      # make the recommended version current
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from cli.args import integer

NAME = "eval"
HELP = "score stored model versions against baselines on the demos (guesses) they had not seen"
DESCRIPTION = (
    "Offline evaluation, straight from the store (SQLite; no services needed). Goal models: "
    "each demo's user input replayed through every version that had not seen it and each "
    "baseline (mean log P(true goal), accuracy against the fraction of the motion seen, t_c, "
    "Brier, calibration), compared with paired bootstrap intervals, and the version to make "
    "current. Observer models: the log-loss and accuracy of later guesses. Writes eval.json, "
    "curves.csv, PNGs and report.html into --out (docs/eval.md says what each holds). The "
    "file: --db, else $ASSIST_DB, else ~/.local/share/assist/assist.db."
)


def _names(text: str) -> tuple[str, ...]:
    return tuple(t.strip() for t in text.split(",") if t.strip())


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--db", help="the store's SQLite file")
    parser.add_argument("--user", help="one user (default: every user in the store)")
    parser.add_argument("--kind", choices=("goal", "observer"), default="goal", help="(goal)")
    parser.add_argument(
        "--versions", help="versions to score, e.g. 0,3,latest (0: the default weights); all"
    )
    parser.add_argument(
        "--split", default="prequential", help="prequential (default) or holdout:F, e.g. 0.2"
    )
    parser.add_argument(
        "--baselines",
        type=_names,
        help="goal: default,straight,uniform,nearest; observer: prior,uniform (all)",
    )
    parser.add_argument("--out", type=Path, default=Path("eval"), help="output folder (eval)")
    parser.add_argument("--seed", type=integer(0), default=0, help="bootstrap seed (0)")
    parser.add_argument(
        "--workers", type=integer(1), default=2, help="processes replaying demos (2)"
    )
    parser.add_argument(
        "--apply", action="store_true", help="make each user's recommended version current"
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def run(args: argparse.Namespace) -> int:
    from cli.progress import progress_bar
    from protocols.messages import GOAL_WEIGHTS, OBSERVER
    from services.eval_report import table, write
    from services.evaluate import EvalError, EvalOptions, evaluate, versions_of, work_of
    from services.store import Store, StoreError, existing_path

    try:
        path = existing_path(args.db)
    except StoreError as exc:
        print(f"assist eval: {exc}", file=sys.stderr)
        return 1
    try:
        options = EvalOptions(
            kind=args.kind,
            versions=versions_of(args.versions) if args.versions else None,
            split=args.split,
            baselines=args.baselines,
            seed=args.seed,
        )
        users = None if args.user is None else [args.user]
        with Store(path) as store:
            if args.user is not None and args.user not in store.users():
                raise EvalError(f"no user {args.user!r} in {path}")
            total = work_of(store, users, args.kind)
            with progress_bar(total, args.no_progress, "demo", "eval") as bar:
                body = evaluate(store, users, options, bar.update, args.workers)
            lines = table(body)
            print("\n".join(lines) if lines else f"no users in {path}")
            written = write(body, args.out, lines)
            print(f"wrote {', '.join(str(p) for p in written[:2])}, ... ({len(written)} files)")
            if args.apply:
                kind = GOAL_WEIGHTS if args.kind == "goal" else OBSERVER
                for user, result in body["users"].items():
                    pick = result["recommendation"]
                    if pick["version"] is None:
                        print(f"{user}: nothing to apply ({pick['reason']})")
                    elif pick["version"] == pick["current"]:
                        print(f"{user}: v{pick['version']} is current already")
                    else:
                        store.rollback(user, kind, pick["version"])
                        print(f"{user}: {kind} v{pick['version']} is current now")
    except (EvalError, StoreError) as exc:
        print(f"assist eval: {exc}", file=sys.stderr)
        return 1
    return 0
