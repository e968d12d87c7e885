"""Argument types the commands share: a bad value names its flag and what it may be."""

from __future__ import annotations

import argparse


def integer(low: int, high: int | None = None):
    """An int in [low, high] (no upper bound when high is None)."""
    shown = f"at least {low}" if high is None else f"{low} to {high}"

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"must be a whole number ({shown}), got {text!r}"
            ) from None
        if value < low or (high is not None and value > high):
            raise argparse.ArgumentTypeError(f"must be {shown}, got {value}")
        return value

    return parse


def number(low: float, high: float | None = None, strict: bool = False):
    """A float in [low, high] (above low where `strict`)."""
    bound = f"above {low}" if strict else f"at least {low}"
    shown = bound if high is None else f"{bound} and at most {high}"

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be a number ({shown}), got {text!r}") from None
        below = value <= low if strict else value < low
        if not value == value or below or (high is not None and value > high):
            raise argparse.ArgumentTypeError(f"must be {shown}, got {text}")
        return value

    return parse


def arbitration(text: str) -> str:
    """An arbitration spec the services accept: a named mode, a ramp, adaptive, or
    hindsight."""
    from learners.assist.arbitration import check_spec

    try:
        check_spec(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return text


def arbitration_help(default: str) -> str:
    from learners.assist.arbitration import ARBITRATION_MODES

    modes = ", ".join(ARBITRATION_MODES)
    return (
        f"{modes}, adaptive (chosen each episode from the task's difficulty and the robot's "
        f"record with you), ramp:LOW:HIGH:ALPHA_MAX[:top|margin], or hindsight[:GAIN] "
        f"(acts for the whole belief instead of blending; default {default})"
    )
