"""assist eval: how well each stored model version predicts what its user did next.

assist eval --db assist.db --user alice
assist eval --db assist.db --versions 0,3,latest --split holdout:0.2 --out eval
                                       # each run in eval/<timestamp>; eval/latest: the newest
assist eval --db assist.db --kind observer --user alice
assist eval --db assist.db --user alice --apply      # make the recommended version current
assist eval --db assist.db --kind observer --fit-prior  # refit the population prior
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
    "current. Observer models: the log-loss and accuracy of later guesses. Each run writes "
    "eval.json, curves.csv, PNGs and report.html into a folder of its own, OUT/<timestamp>, "
    "and points OUT/latest at it once complete (docs/eval.md says what each holds). Nothing "
    "to score (no guesses, no demo that reached a goal) is one line and exit 1. The file: "
    "--db, else $ASSIST_DB, else ~/.local/share/assist/assist.db."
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
    parser.add_argument(
        "--out",
        type=Path,
        default=Path("eval"),
        help="base folder: each run in OUT/<timestamp>, OUT/latest the newest (eval)",
    )
    parser.add_argument("--seed", type=integer(0), default=0, help="bootstrap seed (0)")
    parser.add_argument(
        "--workers", type=integer(1), default=2, help="processes replaying demos (2)"
    )
    parser.add_argument(
        "--apply", action="store_true", help="make each user's recommended version current"
    )
    parser.add_argument(
        "--fit-prior",
        action="store_true",
        help="observer: fit the population prior a new user starts from on every user's "
        "guesses, save it as its next version (user @population in `assist models`) and "
        "show each user's answers predicted from the flat prior and from the prior fitted "
        "without them",
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def _nothing(kind: str, path: Path, user: str | None) -> str:
    """The line for a store (a user) with nothing to score."""
    what = "observer guesses" if kind == "observer" else "demos to score"
    return f"no {what}{'' if user is None else f' of {user!r}'} in {path}"


def fit_prior(path: Path) -> int:
    """`--fit-prior`: the population prior refitted, saved, and how it does."""
    from services.population import POPULATION, fit_prior
    from services.store import Store

    with Store(path) as store:
        fitted = fit_prior(store)
    print(f"{'user':<24} {'guesses':>7}  {'flat prior':>10}  {'population':>10}  (log-loss/answer)")
    for user, row in fitted["scores"].items():
        population = row.get("population")
        told = "-" if population is None else f"{population:.3f}"
        print(f"{user[:24]:<24} {row['guesses']:>7}  {row['flat']:>10.3f}  {told:>10}")
    version = fitted["version"]
    print(
        f"population prior v{version}: {fitted['users']} users, {fitted['guesses']} guesses; "
        f"new users start from it"
        + (
            f" (back: assist models rollback --user {POPULATION} --kind observer "
            f"--version {version - 1})"
            if version > 1
            else ""
        )
    )
    return 0


def run(args: argparse.Namespace) -> int:
    from datetime import datetime

    from cli.progress import progress_bar
    from protocols.messages import GOAL_WEIGHTS, OBSERVER
    from services.eval_common import EvalError, EvalOptions, versions_of
    from services.eval_report import LATEST, project_commit, table, write_run
    from services.eval_results import scored
    from services.evaluate import evaluate, work_of
    from services.store import Store, StoreError, existing_path

    try:
        path = existing_path(args.db)
        if args.fit_prior:
            if args.kind != "observer":
                print("assist eval: --fit-prior is for --kind observer", file=sys.stderr)
                return 2
            return fit_prior(path)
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
            body = None
            if total:
                with progress_bar(total, args.no_progress, "demo", "eval") as bar:
                    body = evaluate(store, users, options, bar.update, args.workers)
            if body is None or not any(scored(body, r) for r in body["users"].values()):
                print(f"assist eval: {_nothing(args.kind, path, args.user)}", file=sys.stderr)
                return 1
            print("\n".join(table(body)))
            context = {
                "store": str(path.resolve()),
                "date": datetime.now().astimezone().isoformat(timespec="seconds"),
                "commit": project_commit(),
            }
            folder = write_run(body, args.out, context)
            pngs = len(list(folder.glob("*.png")))
            linked = (args.out / LATEST).resolve() == folder.resolve()
            print(
                f"wrote {folder} (eval.json, curves.csv, report.html, {pngs} PNGs)"
                + (f"; {args.out / LATEST} points at it" if linked else "")
            )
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
