import itertools
import math

import numpy as np
import pytest

from learners.assist.arbitration import (
    ARBITRATION_MODES,
    Arbitration,
    arbitration_from_spec,
    blend,
    check_spec,
)
from learners.assist.assistance import Assistant, StraightLineP
from learners.base.geometry import hand_orientation
from learners.base.goals import Goal, GoalSet, Grasp
from learners.intent.prediction import GoalPredictor

DOWN = np.array([0.0, 0.0, -1.0])
HAND = hand_orientation(DOWN, np.array([0.0, -1.0, 0.0]))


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


@pytest.mark.parametrize(
    "spec",
    [
        "timid",
        "aggressive:yield",
        "timid:yield",
        "ramp:0.2:0.8:0.5",
        "ramp:0.2:0.8:0.5:margin:yield",
    ],
)
def test_a_spec_names_its_member_and_parses_back_to_it(spec):
    member = arbitration_from_spec(spec)
    assert member.name == spec and arbitration_from_spec(member.name) == member
    assert member.yields == spec.endswith(":yield")
    if member.yields:  # the twin differs from its base in yielding only
        base = arbitration_from_spec(spec.removesuffix(":yield"))
        assert not base.yields
        assert (member.low, member.high, member.alpha_max, member.confidence) == (
            base.low,
            base.high,
            base.alpha_max,
            base.confidence,
        )


@pytest.mark.parametrize(
    ("spec", "message"),
    [
        ("aggressive:yield:yield", "unknown arbitration 'aggressive:yield:yield'"),
        ("ramp:0.2:0.8:0.5:yield:margin", "unknown arbitration"),  # the suffix comes last
        ("yield", "unknown arbitration"),
        ("bold:yield", "unknown arbitration 'bold:yield'"),
        ("ramp:a:0.8:0.5:yield", "floats in 'ramp:a:0.8:0.5:yield'"),
        ("ramp:0.8:0.2:0.5:yield", "low < high"),
        ("adaptive:yield", "always yields"),
    ],
)
def test_a_bad_spec_is_refused_saying_why(spec, message):
    with pytest.raises(ValueError, match=message):
        check_spec(spec)
    check_spec("adaptive")  # a session option, not a member


def two_goals() -> GoalSet:
    grasp = lambda x, y: Grasp(np.array([x, y, 0.05]), HAND, DOWN)  # noqa: E731
    return GoalSet([Goal("left", (grasp(0.5, 0.2),)), Goal("right", (grasp(0.5, -0.2),))])


def alphas(spec: str, user: np.ndarray, ticks: int = 10) -> list[float]:
    """Alpha over the first ticks of an assistant sure of the left goal, the user's input
    fixed."""
    goals = two_goals()
    predictor = GoalPredictor(goals, prior=np.array([0.95, 0.05]))
    assistant = Assistant(predictor, arbitration_from_spec(spec), StraightLineP(goals))
    position = np.array([0.3, 0.0, 0.3])
    return [assistant.step(position, HAND, user, 0.01).alpha for _ in range(ticks)]


@pytest.mark.parametrize("base", ["timid", "aggressive"])
def test_a_yield_member_gives_way_to_a_user_pushing_against_p_and_its_base_does_not(base):
    toward_right = np.array([0.0, -0.1, 0.0, 0.0, 0.0, 0.0])  # against P, which goes left
    held, yielded = alphas(base, toward_right), alphas(f"{base}:yield", toward_right)
    assert all(h > 0.3 for h in held)  # sure of the left goal: the base keeps leading
    assert all(y < 0.5 * h for y, h in zip(yielded, held, strict=True))
    toward_left = np.array([0.05, 0.1, -0.05, 0.0, 0.0, 0.0])  # with P: nothing to yield to
    assert alphas(f"{base}:yield", toward_left) == alphas(base, toward_left)
