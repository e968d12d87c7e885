"""assist export: the store's episodes as a dataset other tools read.

assist export --format lerobot --db assist.db --out dataset
assist export --format csv --db assist.db --out csv --user alice
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

NAME = "export"
HELP = "write the stored episodes as a LeRobot v3 dataset or as CSV"
DESCRIPTION = (
    "Every episode in the store (SQLite; no services needed), or one user's, as a LeRobot "
    "dataset v3 (parquet: the arm's state, the blended command, the user's input, the belief, "
    "alpha, per frame at 100 Hz) or as two CSV files (episodes.csv, frames.csv) for a "
    "spreadsheet. The file: --db, else $ASSIST_DB, else ~/.local/share/assist/assist.db."
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--format", choices=("lerobot", "csv"), default="lerobot", help="(lerobot)")
    parser.add_argument("--db", help="the store's SQLite file")
    parser.add_argument("--out", type=Path, required=True, help="the folder to write into")
    parser.add_argument("--user", help="only this user's episodes (default: everyone's)")


def run(args: argparse.Namespace) -> int:
    from services.export import export_csv, export_lerobot
    from services.store import Store, StoreError, existing_path

    try:
        path = existing_path(args.db)
    except StoreError as exc:
        print(f"assist export: {exc}", file=sys.stderr)
        return 1
    if args.out.exists() and any(args.out.iterdir()):
        print(f"assist export: {args.out} is not empty", file=sys.stderr)
        return 1
    try:
        with Store(path) as store:
            if args.user is not None and args.user not in store.users():
                print(f"assist export: no user {args.user!r} in {path}", file=sys.stderr)
                return 1
            write = export_lerobot if args.format == "lerobot" else export_csv
            done = write(store, args.out, args.user)
    except StoreError as exc:
        print(f"assist export: {exc}", file=sys.stderr)
        return 1
    print(f"wrote {done.episodes} episodes, {done.frames} frames to {args.out} ({args.format})")
    if done.left_out:
        print(
            f"left out {done.left_out} demos recorded before the arm's joints were kept",
            file=sys.stderr,
        )
    return 0
