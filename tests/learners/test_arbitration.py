import itertools
import math

import numpy as np
import pytest

from learners.arbitration import ARBITRATION_MODES, Arbitration, arbitration_from_spec, blend


@pytest.mark.parametrize("name", sorted(ARBITRATION_MODES))
def test_alpha_is_monotone_in_confidence_and_bounded(name):
    mode = ARBITRATION_MODES[name]
    alphas = [mode.alpha(c) for c in np.linspace(0, 1, 201)]
    assert all(0.0 <= a <= 1.0 for a in alphas)
    assert all(b >= a for a, b in itertools.pairwise(alphas))


def test_timid_never_exceeds_aggressive_and_none_is_zero():
    for c in np.linspace(0, 1, 101):
        assert ARBITRATION_MODES["timid"].alpha(c) <= ARBITRATION_MODES["aggressive"].alpha(c)
        assert ARBITRATION_MODES["none"].alpha(c) == 0.0
    assert ARBITRATION_MODES["timid"].alpha(1.0) == pytest.approx(0.4)
    assert ARBITRATION_MODES["aggressive"].alpha(0.7) == pytest.approx(0.9)


def test_margin_confidence():
    mode = Arbitration("m", 0.0, 1.0, 1.0, confidence="margin")
    assert mode.confidence_of(np.array([0.5, 0.3, 0.2])) == pytest.approx(0.2)


def test_blend_endpoints_and_mix():
    user, robot = np.ones(6), np.zeros(6)
    np.testing.assert_allclose(blend(user, robot, 0.0), user)
    np.testing.assert_allclose(blend(user, robot, 1.0), robot)
    np.testing.assert_allclose(blend(user, robot, 0.25), 0.75 * user)


def test_specs_and_bad_input():
    ramp = arbitration_from_spec("ramp:0.2:0.8:0.5:margin")
    assert (ramp.low, ramp.high, ramp.alpha_max, ramp.confidence) == (0.2, 0.8, 0.5, "margin")
    with pytest.raises(ValueError, match="unknown arbitration"):
        arbitration_from_spec("bold")
    with pytest.raises(ValueError, match="low < high"):
        Arbitration("x", 0.8, 0.2, 0.5)
    with pytest.raises(ValueError, match="finite"):
        ARBITRATION_MODES["timid"].alpha(math.nan)
    with pytest.raises(ValueError, match="finite"):
        blend(np.array([math.nan] * 6), np.zeros(6), 0.5)
    with pytest.raises(ValueError, match="alpha"):
        blend(np.zeros(6), np.zeros(6), 1.5)


def test_a_yielding_member_gives_way_only_while_the_user_pushes_against_p():
    bold = ARBITRATION_MODES["aggressive"]
    yielding = Arbitration("y", bold.low, bold.high, bold.alpha_max, yields=True)
    p = np.array([0.1, 0.0, 0.0])
    alpha = bold.alpha(0.95)
    assert yielding.yielded(alpha, np.array([0.05, 0.05, 0.0]), p) == alpha  # 45 degrees
    assert yielding.yielded(alpha, np.array([0.0, 0.05, 0.0]), p) == pytest.approx(alpha)
    against = [
        yielding.yielded(alpha, 0.05 * np.array([math.cos(a), math.sin(a), 0.0]), p)
        for a in np.linspace(math.pi / 2, math.pi, 10)
    ]
    assert all(b <= a + 1e-12 for a, b in itertools.pairwise(against))
    assert against[-1] == pytest.approx(0.0, abs=1e-12)
    # a hand at rest, or no P, is not pushing back; the fixed modes never yield
    assert yielding.yielded(alpha, np.array([-0.005, 0.0, 0.0]), p) == alpha
    assert yielding.yielded(alpha, -p, np.zeros(3)) == alpha
    assert bold.yielded(alpha, -p, p) == alpha
