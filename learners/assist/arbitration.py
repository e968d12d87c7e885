"""Arbitration: how much of the robot's P (its next action toward the goal it believes in)
to blend into the user's input U.

    a = (1 - alpha) U + alpha P,    alpha = ramp(confidence)

The principle (Dragan & Srinivasa): alpha is moderated by how good the prediction is. The
family here is a linear ramp from 0 at confidence `low` to `alpha_max` at `high`; timid and
aggressive are two points of it, and a user may have any other. Confidence is the top
posterior probability, or the margin between the top two.

Any member may also yield (`Arbitration.yielded`, the one yield rule): give way while the
user's input points against P. A spec asks for it with a `:yield` suffix (`aggressive:yield`,
`ramp:0.3:0.7:0.9:margin:yield`), so a fixed mode has a yielding twin and a comparison with
adaptive arbitration (learners/assist/adaptive.py), whose members always yield, can hold the yield
equal.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from learners.assist.hindsight import HINDSIGHT, Hindsight, hindsight_from_spec

CONFIDENCE_MEASURES = ("top", "margin")
YIELD_SPEED = 0.01  # m/s
YIELD_SUFFIX = ":yield"


@dataclass(frozen=True)
class Arbitration:
    name: str
    low: float
    high: float
    alpha_max: float
    confidence: str = "top"
    yields: bool = False  # give way while the user pushes against P (`yielded`)

    def __post_init__(self) -> None:
        if not (0.0 <= self.alpha_max <= 1.0):
            raise ValueError(f"alpha_max must be in [0, 1], got {self.alpha_max}")
        if not (0.0 <= self.low < self.high <= 1.0):
            raise ValueError(f"need 0 <= low < high <= 1, got {self.low}, {self.high}")
        if self.confidence not in CONFIDENCE_MEASURES:
            raise ValueError(
                f"confidence must be one of {CONFIDENCE_MEASURES}, got {self.confidence!r}"
            )

    def confidence_of(self, posterior: np.ndarray) -> float:
        if self.confidence == "top" or len(posterior) == 1:
            return float(posterior.max())
        second, first = np.partition(posterior, -2)[-2:]
        return float(first - second)

    def alpha(self, confidence: float) -> float:
        """Blend weight for a confidence in [0, 1]; non-decreasing in confidence."""
        if not math.isfinite(confidence):
            raise ValueError(f"confidence must be finite, got {confidence}")
        ramp = (confidence - self.low) / (self.high - self.low)
        return self.alpha_max * min(1.0, max(0.0, ramp))

    def yielded(self, alpha: float, user_linear: np.ndarray, p_linear: np.ndarray) -> float:
        """alpha as a member that yields blends it: in full while the user's input and P's
        (their linear parts) are at most 90 degrees apart, falling to 0 as the user pushes
        straight against P (cos -1), the belief's confidence notwithstanding. A belief sure
        of the wrong goal turns only as the user's input argues it out; meanwhile a robot
        that holds its course carries the hand the wrong way. An input slower than
        YIELD_SPEED is not read as pushing back. Members that do not yield keep alpha. Written
        once: adaptive members and `:yield` members alike yield here."""
        if not self.yields:
            return alpha
        user_speed = float(np.linalg.norm(user_linear))
        p_speed = float(np.linalg.norm(p_linear))
        if user_speed < YIELD_SPEED or p_speed == 0.0:
            return alpha
        agreement = float(np.dot(user_linear, p_linear)) / (user_speed * p_speed)
        return alpha * min(1.0, max(0.0, 1.0 + agreement))


ARBITRATION_MODES: dict[str, Arbitration] = {
    "none": Arbitration("none", 0.0, 1.0, 0.0),
    "timid": Arbitration("timid", 0.6, 1.0, 0.4),
    "aggressive": Arbitration("aggressive", 0.3, 0.7, 0.9),
}


# A session option, not a member: the assist service picks a member for each episode from the
# task's difficulty and the predictor's record with the user (learners/assist/adaptive.py)
ADAPTIVE = "adaptive"


def check_spec(spec: str) -> None:
    """ValueError unless `spec` is one a session may ask for: a member's, or adaptive."""
    if spec != ADAPTIVE:
        arbitration_from_spec(spec)


def check_demo_arbitration(name: str) -> None:
    """ValueError unless `name` is what a demo may say assisted it: a member's spec, or the
    member an adaptive session chose (`adaptive:LOW:HIGH:ALPHA_MAX`,
    learners/assist/adaptive.py)."""
    parts = name.split(":")
    if parts[0] == ADAPTIVE and len(parts) == 4:
        _member("ramp:" + ":".join(parts[1:]), name)
    else:
        arbitration_from_spec(name)


def arbitration_from_spec(spec: str) -> Arbitration | Hindsight:
    """A named mode, or `ramp:LOW:HIGH:ALPHA_MAX[:top|margin]` for any other member; either
    with `:yield` for its yielding twin; or `hindsight[:GAIN]`, the tick's other way to
    assist (learners/assist/hindsight.py). The member's name is the spec, so a demo's
    `arbitration` parses back to the member that assisted it."""
    if spec.split(":")[0] == HINDSIGHT:
        return hindsight_from_spec(spec)
    if spec.endswith(YIELD_SUFFIX):
        base = spec[: -len(YIELD_SUFFIX)]
        if base == ADAPTIVE:
            raise ValueError(f"{spec!r}: {ADAPTIVE} arbitration always yields; ask for {ADAPTIVE}")
        member = _member(base, spec)
        return dataclasses.replace(member, name=spec, yields=True)
    return _member(spec, spec)


def _member(base: str, spec: str) -> Arbitration:
    """The member `base` (a spec without `:yield`) names; errors quote the whole `spec`."""
    if base in ARBITRATION_MODES:
        return ARBITRATION_MODES[base]
    parts = base.split(":")
    if parts[0] != "ramp" or len(parts) not in (4, 5):
        raise ValueError(
            f"unknown arbitration {spec!r}: use one of {sorted(ARBITRATION_MODES)}, "
            f"{ADAPTIVE} (sessions), ramp:LOW:HIGH:ALPHA_MAX[:top|margin], or "
            f"{HINDSIGHT}[:GAIN]; a member's spec with {YIELD_SUFFIX} after it yields while "
            f"the user pushes against P"
        )
    try:
        low, high, alpha_max = (float(p) for p in parts[1:4])
    except ValueError as exc:
        raise ValueError(f"ramp numbers must be floats in {spec!r}") from exc
    measure = parts[4] if len(parts) == 5 else "top"
    return Arbitration(base, low, high, alpha_max, measure)


def blend(user: np.ndarray, p: np.ndarray, alpha: float) -> np.ndarray:
    """(1 - alpha) U + alpha P, for twists (or any vectors) of the same shape."""
    if not (0.0 <= alpha <= 1.0):
        raise ValueError(f"alpha must be in [0, 1], got {alpha}")
    user = np.asarray(user, dtype=float)
    p = np.asarray(p, dtype=float)
    if user.shape != p.shape:
        raise ValueError(f"shapes differ: user {user.shape}, P {p.shape}")
    if not math.isfinite(float(user.sum()) + float(p.sum())):
        raise ValueError("user input and P must be finite")
    return (1.0 - alpha) * user + alpha * p
