"""How a written evaluation is named and read, shared by the table and plots
(services/eval_report.py) and the page (services/eval_html.py): its file names, a user's
file-name slug, how much a user's evaluation scored and a comparison looked up."""

from __future__ import annotations

import re
import zlib

from services.eval_common import MIN_INTERVAL

EVAL_JSON = "eval.json"
CURVES_CSV = "curves.csv"
NO_INTERVAL = f"n<{MIN_INTERVAL}"


def slug(user: str) -> str:
    """A file-name-safe form of a user's name (a checksum where characters were replaced,
    so two names never share a file)."""
    safe = re.sub(r"[^A-Za-z0-9_.-]", "_", user)[:60]
    return safe if safe == user else f"{safe}-{zlib.crc32(user.encode()):08x}"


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


def comparison(comparisons: list[dict], a: str, b: str) -> dict | None:
    """The comparison of a with b (a minus b), None where it was not made."""
    return next((c for c in comparisons if c["a"] == a and c["b"] == b), None)
