"""The questionnaires a protocol asks after a block (docs/study.md): each instrument's items,
which a page draws, and the check of an answer, which the server makes before it is kept.

- `preference`: which of the block's two modes the participant preferred, and how strongly
  (1 a little, 2 clearly, 3 strongly), as in the abstract's fig. 2. The modes are named to the
  participant by the order they met them in ("the first way", "the second way"), never by
  the study's names for them.
- `tlx`: NASA-TLX's six workload scales (Hart & Staveland 1988), 0-100 in steps of 5, raw
  (no pairwise weighting: the raw TLX, Hart 2006).
- `trust`: two 7-point items, trust in the robot and the control felt (1 not at all, 7 fully).
- `free_text`: anything else, at most 2,000 characters.
"""

from __future__ import annotations

import math

TLX_SCALES = (
    ("mental", "Mental demand: how mentally demanding was the task?"),
    ("physical", "Physical demand: how physically demanding was the task?"),
    ("temporal", "Temporal demand: how hurried or rushed was the pace of the task?"),
    ("performance", "Performance: how successful were you in doing what you were asked?"),
    ("effort", "Effort: how hard did you have to work to reach your level of performance?"),
    ("frustration", "Frustration: how insecure, discouraged, irritated or stressed were you?"),
)
TRUST_ITEMS = (
    ("trust", "I trusted the robot to do what I wanted."),
    ("control", "I felt in control of the robot."),
)
MAX_TEXT = 2000


def items(instrument: str, modes: list[str]) -> list[dict]:
    """What a page draws for `instrument` after a block whose modes (in the order met) are
    `modes`: each item's name, label, kind and range."""
    if instrument == "preference":
        ways = [f"the {'first' if i == 0 else 'second'} way the robot helped" for i in range(2)]
        return [
            {
                "name": "preferred",
                "label": "Which way did you prefer?",
                "kind": "choice",
                "options": [*ways, "no preference"],
            },
            {
                "name": "strength",
                "label": "How strongly? (1 a little, 3 strongly)",
                "kind": "scale",
                "low": 1,
                "high": 3,
                "step": 1,
            },
        ]
    if instrument == "tlx":
        return [
            {"name": n, "label": label, "kind": "scale", "low": 0, "high": 100, "step": 5}
            for n, label in TLX_SCALES
        ]
    if instrument == "trust":
        return [
            {"name": n, "label": label, "kind": "scale", "low": 1, "high": 7, "step": 1}
            for n, label in TRUST_ITEMS
        ]
    if instrument == "free_text":
        return [
            {
                "name": "text",
                "label": "Anything you would like to tell us?",
                "kind": "text",
                "max": MAX_TEXT,
            }
        ]
    raise ValueError(f"unknown instrument {instrument!r}")


def checked_answer(instrument: str, answer, modes: list[str]) -> dict:
    """The answer as it is kept (a preference names the mode chosen: `modes`, in the order
    met, the participant saw as the first and second way); ValueError saying what is wrong."""
    if not isinstance(answer, dict):
        raise ValueError("an answer is an object of the items' values")
    wanted = {item["name"]: item for item in items(instrument, modes)}
    if set(answer) != set(wanted):
        raise ValueError(f"{instrument} answers exactly {', '.join(wanted)}")
    out = {}
    for name, item in wanted.items():
        value = answer[name]
        if item["kind"] == "choice":
            if value not in item["options"]:
                raise ValueError(f"{name}: one of {item['options']}")
            out[name] = value
        elif item["kind"] == "scale":
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise ValueError(f"{name}: a number")
            low, high, step = item["low"], item["high"], item["step"]
            if not (math.isfinite(value) and low <= value <= high and (value - low) % step == 0):
                raise ValueError(f"{name}: {low} to {high} in steps of {step}")
            out[name] = int(value)
        else:
            if not isinstance(value, str) or len(value) > item["max"]:
                raise ValueError(f"{name}: text of at most {item['max']} characters")
            out[name] = value
    if instrument == "preference":
        options = wanted["preferred"]["options"]
        chosen = options.index(out["preferred"])
        preferred = modes[chosen] if chosen < len(modes) else None
        return {
            "modes": sorted(modes),
            "order": list(modes),
            "preferred": preferred,
            "strength": out["strength"] if preferred else 0,
        }
    return out
