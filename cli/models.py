"""assist models: the stored per-user models (the SQLite store), no services needed.

assist models list
assist models history --user alice
assist models rollback --user alice --version 2
assist models export --user alice --out alice.json
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from cli.args import integer
from protocols.messages import GOAL_WEIGHTS, MODEL_KINDS, OBSERVER

NAME = "models"
HELP = "inspect and manage the stored per-user models"
DESCRIPTION = (
    "Every user's model versions in the store (SQLite). The file: --db, else $ASSIST_DB, "
    "else ~/.local/share/assist/assist.db."
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--db", help="the store's SQLite file")
    actions = parser.add_subparsers(dest="action", required=True, metavar="ACTION")
    listing = actions.add_parser(
        "list",
        help="every user's current models",
        description="One line per user and model kind: the current version, when it was "
        "made, its metrics at fit time.",
    )
    show = actions.add_parser(
        "show", help="one model version, whole", description="The current version, or --version."
    )
    history = actions.add_parser(
        "history",
        help="every version of a user's models",
        description="Every version, oldest first; * marks the current.",
    )
    rollback = actions.add_parser(
        "rollback",
        help="make an earlier version current again",
        description="The later versions stay in the history.",
    )
    export = actions.add_parser(
        "export",
        help="everything stored for a user, as JSON",
        description="Sessions, model versions and demos of USER.",
    )
    export.add_argument("--out", help="write to this file instead of stdout")
    for sub in (show, history, rollback, export):
        sub.add_argument("--user", required=True, help="the user's name")
    for sub in (show, history, rollback):
        sub.add_argument(
            "--kind", choices=MODEL_KINDS, default=GOAL_WEIGHTS, help=f"model kind ({GOAL_WEIGHTS})"
        )
    show.add_argument("--version", type=integer(1), help="a version (default: the current one)")
    rollback.add_argument(
        "--version", type=integer(1), required=True, help="the version to make current"
    )
    for sub in (listing, history):
        sub.add_argument(
            "--json", action="store_true", help="print every stored field as JSON instead"
        )
    for sub in (listing, show, history, rollback, export):
        sub.add_argument("--db", default=argparse.SUPPRESS, help="the store's SQLite file")


COLUMNS = f"{'user':<16} {'kind':<15} {'version':>7}  {'made':<16} {'from':>8}  summary"


def _row(model: dict, mark: str = "") -> str:
    """One model version as a person reads it: who, which, when, and a short summary."""
    made = model["created_at"].replace("T", " ")[:16]
    return (
        f"{mark}{model['user'][:16]:<16} {model['kind'][:15]:<15} {'v' + str(model['version']):>7}"
        f"  {made:<16} {_learned_from(model):>8}  {summary(model)}"
    )


def _learned_from(model: dict) -> str:
    demo = model.get("learned_from")
    return "-" if demo is None else f"demo {demo}"


def summary(model: dict) -> str:
    """What a version serves and the evidence for it, in a few numbers."""
    metrics, params = model["metrics"], model["params"]
    if model["kind"] == GOAL_WEIGHTS:
        parts = [f"serves {params.get('served', 'learned')}"]
        if "demos" in metrics:
            demos = metrics["demos"]
            parts.append(f"{demos} demo{'' if demos == 1 else 's'}")
        gains = (metrics.get("selection") or {}).get("gain_over_served", {})
        if gains:
            name, gain = max(gains.items(), key=lambda item: item[1]["mean"])
            low = "n<3" if gain["low"] is None else f"{gain['low']:+.3f}"
            parts.append(f"best other {name} {gain['mean']:+.3f} (low {low})")
        return ", ".join(parts)
    if model["kind"] == OBSERVER and "users" in metrics:  # the population prior
        return f"population prior of {metrics['users']} users, {metrics['guesses']} guesses"
    if model["kind"] == OBSERVER:
        answered = metrics.get("answered")
        session = metrics.get("session")
        told = [f"{answered} guess{'' if answered == 1 else 'es'}"] if answered is not None else []
        return ", ".join([*told, *([f"session {session}"] if session else [])])
    return f"{len(metrics)} metrics (--json shows them)"


def _lines(args: argparse.Namespace, store) -> list[str]:
    """What the action prints, line by line."""
    if args.action == "list":
        rows = store.current_models()
        if args.json:
            return [json.dumps(rows)]
        if not rows:
            return [f"no models stored yet in {store.path}"]
        return [COLUMNS, *(_row(r) for r in rows)]
    if args.action == "show":
        return [json.dumps(store.model(args.user, args.kind, args.version), indent=2)]
    if args.action == "history":
        rows = store.history(args.user, args.kind)
        if args.json:
            return [json.dumps(rows)]
        lines = ["  " + COLUMNS, *(_row(r, "* " if r["current"] else "  ") for r in rows)]
        return [*lines, "(* the current version)"]
    if args.action == "rollback":
        row = store.rollback(args.user, args.kind, args.version)
        return [f"{args.user}: {row['kind']} v{row['version']} is current again"]
    text = json.dumps(store.export(args.user), indent=2)
    if not args.out:
        return [text]
    Path(args.out).write_text(text)
    return [f"wrote {args.out}"]


def run(args: argparse.Namespace) -> int:
    from services.store import Store, StoreError, existing_path

    try:
        with Store(existing_path(args.db)) as store:
            for line in _lines(args, store):
                print(line)
    except StoreError as exc:
        print(f"assist models: {exc}", file=sys.stderr)
        return 1
    return 0
