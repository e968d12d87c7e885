"""A bank of cues for reading motion: the observer model's three (path by eq. 8, orientation,
aperture: learners/legibility/observer.py) and five more that people are known to read, so
that a readout over the bank can fit observers outside the three-cue family:

    heading     the angle between the hand's recent velocity (over VELOCITY_WINDOW) and the
                direction to each goal, in units of HEADING_SCALE; 0 while the hand is still
    contact     time to contact at that velocity (distance over closing speed), in units
                of CONTACT_SCALE, at most CONTACT_CAP for a goal the hand does not close on
    pointing    the distance of each goal from the ray along the approach axis, in units of
                POINT_SCALE, read as the gripper tilts (fully from POINT_FULL_TILT)
    fit         the opening's slack over each object's width, in units of FIT_SCALE, an
                object wider than the opening FIT_WIDER more; read as the gripper closes
    nearness    the distance from the hand to each goal, in units of NEAR_SCALE

Each is an evidence score (higher: that goal more likely), about one unit between
neighbouring goals at mid-reach, like the three cues. Pure numpy.
"""

from __future__ import annotations

import numpy as np

from learners.legibility.observer import DOWN, OPEN, Layout, Snippet, cue_features

BANK = ("path", "orientation", "aperture", "heading", "contact", "pointing", "fit", "nearness")
VELOCITY_WINDOW = 0.2  # s
MIN_SPEED = 0.01  # m/s
HEADING_SCALE = np.radians(10.0)
CONTACT_SCALE = 0.5  # s
CONTACT_CAP = 10.0
POINT_SCALE = 0.05  # m
POINT_MIN_TILT = np.radians(5.0)
POINT_FULL_TILT = np.radians(25.0)
FIT_SCALE = 0.01  # m
FIT_CLOSED = 0.015  # m closed from open: read fully
FIT_WIDER = 5.0
NEAR_SCALE = 0.05  # m


def recent_velocity(snippet: Snippet, window: float = VELOCITY_WINDOW) -> np.ndarray:
    """The hand's mean velocity over the last `window` s at every sample: (K, 3)."""
    times, positions = snippet.times, snippet.positions
    earlier = np.searchsorted(times, times - window, side="left")
    span = times - times[earlier]
    velocity = (positions - positions[earlier]) / np.maximum(span, 1e-9)[:, None]
    velocity[span <= 0] = 0.0
    return velocity


def bank_features(layout: Layout, snippet: Snippet) -> np.ndarray:
    """Every sample's evidence for every goal, per cue of BANK: (K, G, 8)."""
    here = snippet.positions[:, None, :]
    to_goal = layout.goals[None] - here  # (K, G, 3)
    distance = np.linalg.norm(to_goal, axis=2)
    velocity = recent_velocity(snippet)
    speed = np.linalg.norm(velocity, axis=1)[:, None]
    moving = speed >= MIN_SPEED
    closing = np.einsum("kgi,ki->kg", to_goal, velocity) / np.maximum(distance, 1e-12)
    cos = closing / np.maximum(speed, 1e-12)
    heading = np.where(moving, -np.arccos(np.clip(cos, -1.0, 1.0)) / HEADING_SCALE, 0.0)
    tau = np.where(closing >= MIN_SPEED, distance / np.maximum(closing, 1e-12), np.inf)
    contact = np.where(moving, -np.minimum(tau / CONTACT_SCALE, CONTACT_CAP), 0.0)
    axis = snippet.approach / np.linalg.norm(snippet.approach, axis=1, keepdims=True)
    tilt = np.arccos(np.clip(axis @ DOWN, -1.0, 1.0))
    along = np.maximum(np.einsum("kgi,ki->kg", to_goal, axis), 0.0)
    off = np.linalg.norm(to_goal - along[..., None] * axis[:, None], axis=2)
    read = np.clip((tilt - POINT_MIN_TILT) / (POINT_FULL_TILT - POINT_MIN_TILT), 0.0, 1.0)
    pointing = -read[:, None] * off / POINT_SCALE
    slack = snippet.aperture[:, None] - layout.widths[None]
    misfit = np.where(slack >= 0.0, slack / FIT_SCALE, FIT_WIDER - slack / FIT_SCALE)
    closed = np.clip((OPEN - snippet.aperture) / FIT_CLOSED, 0.0, 1.0)[:, None]
    fit = -closed * misfit
    nearness = -distance / NEAR_SCALE
    extra = np.stack([heading, contact, pointing, fit, nearness], axis=2)
    return np.concatenate([cue_features(layout, snippet), extra], axis=2)
