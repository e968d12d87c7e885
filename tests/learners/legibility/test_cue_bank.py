"""The cue bank against readings worked out by hand (three goals in a row, 0.2 m apart)."""

import numpy as np
import pytest

from learners.legibility.cue_bank import BANK, bank_features
from learners.legibility.observer import DOWN, OPEN, Layout, Snippet, cue_features

LAYOUT = Layout(
    start=np.array([0.0, 0.0, 0.1]),
    goals=np.array([[0.4, -0.2, 0.1], [0.4, 0.0, 0.1], [0.4, 0.2, 0.1]]),
    widths=np.array([0.03, 0.045, 0.06]),
)


def test_the_bank_is_the_three_cues_then_five_read_as_worked_out_by_hand():
    # along x at 0.1 m/s (0.02 m per 0.2 s), to x = 0.2, the gripper tilted toward goal 2
    # and closed to 5 cm at the end
    xs = np.linspace(0.0, 0.2, 11)
    positions = np.column_stack([xs, np.zeros(11), np.full(11, 0.1)])
    approach = np.tile(DOWN, (11, 1))
    toward = LAYOUT.goals[2] - positions[-1]  # the gripper turned to point at goal 2
    approach[-1] = toward / np.linalg.norm(toward)
    aperture = np.full(11, OPEN)
    aperture[-1] = 0.05
    snippet = Snippet(np.arange(11) * 0.2, positions, approach, aperture)
    bank = bank_features(LAYOUT, snippet)
    assert bank.shape == (11, 3, len(BANK))
    assert bank[..., :3] == pytest.approx(cue_features(LAYOUT, snippet))
    end = dict(zip(BANK, bank[-1].T, strict=True))
    assert end["heading"] == pytest.approx([-4.5, 0.0, -4.5])  # 45 degrees off, in 10s
    assert end["contact"] == pytest.approx([-8.0, -4.0, -8.0])  # 4 s and 2 s, in half-seconds
    assert end["fit"] == pytest.approx([-2.0, -0.5, -6.0])  # slack 2 cm, 0.5 cm; too narrow
    assert end["nearness"] == pytest.approx(-np.sqrt([0.08, 0.04, 0.08]) / 0.05)
    # goal 1 lies 45 degrees off the ray, 0.2 sin 45 = 0.141 m from it; goal 0 behind the hand
    assert end["pointing"] == pytest.approx([-np.sqrt(0.08) / 0.05, -0.2 * np.sqrt(0.5) / 0.05, 0])
    start = dict(zip(BANK, bank[0].T, strict=True))  # still, upright and open: nothing read
    for cue in ("heading", "contact", "pointing", "fit"):
        assert start[cue] == pytest.approx([0.0, 0.0, 0.0]), cue


def _curved_motion():
    """A reach that bends toward goal 2, turns the gripper and closes it on the way."""
    t = np.linspace(0.0, 4.0, 21)
    s = t / 4.0
    positions = np.column_stack([0.38 * s, 0.15 * s**2, 0.1 + 0.05 * np.sin(np.pi * s)])
    tilt = 0.4 * s[:, None] * np.array([0.6, 0.8, 0.0])
    approach = DOWN + tilt
    approach /= np.linalg.norm(approach, axis=1, keepdims=True)
    aperture = OPEN - 0.025 * s
    return Snippet(t, positions, approach, aperture)


def test_generation_reads_the_bank_as_the_learner_does_and_its_gradient_is_exact():
    import torch

    from learners.legibility.legible import _bank_features

    motion = _curved_motion()
    as_tensors = [torch.as_tensor(a) for a in (motion.times, motion.positions)]
    rest = [torch.as_tensor(a) for a in (motion.approach, motion.aperture)]
    read = _bank_features(LAYOUT, *as_tensors, *rest).numpy()
    assert read == pytest.approx(bank_features(LAYOUT, motion), abs=1e-9)

    def total(x):
        return _bank_features(LAYOUT, as_tensors[0], x, *rest).sum()

    x = as_tensors[1].clone().requires_grad_(True)
    total(x).backward()
    step = 1e-6
    for k, i in ((10, 0), (15, 1), (20, 2)):  # a few coordinates, by central differences
        up, down = x.detach().clone(), x.detach().clone()
        up[k, i] += step
        down[k, i] -= step
        numeric = (float(total(up)) - float(total(down))) / (2 * step)
        assert float(x.grad[k, i]) == pytest.approx(numeric, rel=1e-4, abs=1e-4)
