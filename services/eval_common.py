"""What goal and observer evaluation share (services/eval_goal.py, services/eval_observer.py):
the options and the error of a request, the split, the versions asked for, the paired
comparison of two predictors and the version it recommends."""

from __future__ import annotations

import math
import zlib
from dataclasses import dataclass

import numpy as np

from learners.costs.selection import STRIDE
from learners.intent.evaluation import paired_bootstrap, recommend

KINDS = ("goal", "observer")
GOAL_BASELINES = ("default", "straight", "uniform", "nearest")
OBSERVER_BASELINES = ("prior", "uniform")
MIN_INTERVAL = 3  # fewer paired episodes than this: a mean, but no bootstrap interval


class EvalError(ValueError):
    """A request `assist eval` cannot answer: an unknown user or version, a bad split."""


@dataclass(frozen=True)
class EvalOptions:
    kind: str = "goal"
    versions: tuple[int | str, ...] | None = None  # None: every version; "latest" allowed
    split: str = "prequential"
    baselines: tuple[str, ...] | None = None  # None: every baseline of the kind
    seed: int = 0
    stride: int = STRIDE

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise EvalError(f"unknown kind {self.kind!r}: one of {', '.join(KINDS)}")
        known = GOAL_BASELINES if self.kind == "goal" else OBSERVER_BASELINES
        for name in self.baselines or ():
            if name not in known:
                raise EvalError(
                    f"unknown baseline {name!r} for {self.kind} models: one of {', '.join(known)}"
                )
        split_of(self.split)

    @property
    def baseline_names(self) -> tuple[str, ...]:
        if self.baselines is not None:
            return self.baselines
        return GOAL_BASELINES if self.kind == "goal" else OBSERVER_BASELINES


def split_of(text: str) -> tuple[str, float | None]:
    """("prequential", None) or ("holdout", F) from `prequential` / `holdout:F`."""
    if text == "prequential":
        return "prequential", None
    name, _, fraction = text.partition(":")
    try:
        value = float(fraction)
    except ValueError:
        value = math.nan
    if name != "holdout" or not 0.0 < value < 1.0:
        raise EvalError(f"split must be prequential or holdout:F with 0 < F < 1, got {text!r}")
    return "holdout", value


def versions_of(text: str) -> tuple[int | str, ...]:
    """`0,3,latest` -> (0, 3, "latest")."""
    out: list[int | str] = []
    for item in text.split(","):
        item = item.strip()
        if item == "latest":
            out.append(item)
        elif item.isdigit():
            out.append(int(item))
        else:
            raise EvalError(f"a version is a number or latest, got {item!r}")
    return tuple(out)


def _seed(seed: int, *names: str) -> int:
    return seed + zlib.crc32("/".join(names).encode())


def chosen_models(user: str, kind: str, models: list[dict], wanted) -> list[dict]:
    """The versions asked for (0: the default weights, which is the `default` baseline)."""
    if wanted is None:
        return models
    by_number = {m["version"]: m for m in models}
    out = []
    for item in wanted:
        if item == 0:
            continue
        if item == "latest":
            if not models:
                raise EvalError(f"user {user!r} has no {kind} model versions")
            item = models[-1]["version"]
        if item not in by_number:
            have = f"{min(by_number)}-{max(by_number)}" if by_number else "none"
            raise EvalError(f"user {user!r} has no {kind} model version {item} (versions: {have})")
        if by_number[item] not in out:
            out.append(by_number[item])
    return sorted(out, key=lambda m: m["version"])


def compare(rows: list[dict], a: str, b: str, metric: str, seed: int) -> dict:
    """a minus b on the episodes both scored: mean and 95% bootstrap interval (no interval
    under MIN_INTERVAL episodes: resampling one or two says nothing of the spread)."""
    pairs = [r["scores"] for r in rows if a in r["scores"] and b in r["scores"]]
    out = {"a": a, "b": b, "metric": metric, "episodes": len(pairs)}
    if not pairs:
        return {**out, "mean": None, "low": None, "high": None}
    diff = np.array([p[a][metric] - p[b][metric] for p in pairs])
    if len(pairs) < MIN_INTERVAL:
        return {**out, "mean": float(diff.mean()), "low": None, "high": None}
    mean, low, high = paired_bootstrap(diff, _seed(seed, a, b, metric))
    return {**out, "mean": mean, "low": low, "high": high}


def recommendation_of(models: list[dict], comparisons: list[dict], pairs: dict, against: str):
    """The version to make current from each version's comparison with the baseline
    (`pairs`: version -> the comparison's (a, b), a - b being its gain)."""
    found = {(c["a"], c["b"]): c for c in comparisons}
    gains = {
        version: (found[pair]["episodes"], found[pair]["mean"], found[pair]["low"])
        for version, pair in pairs.items()
        if pair in found and found[pair]["episodes"]
    }
    current = next((m["version"] for m in models if m["current"]), None)
    pick, reason = recommend(gains, current)
    return {
        "version": pick,
        "current": current,
        "reason": reason.replace("the default weights", against),
    }
