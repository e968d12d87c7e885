"""The observers outside the model's family, each against a reading worked out by hand for a
motion built for it (three goals in a row across the table, 0.2 m apart)."""

import numpy as np
import pytest

from learners.legibility.observer import DOWN, OPEN, Layout, Snippet
from sim.outside_observers import (
    FAMILIES,
    OutsideObserver,
    draw_outside,
    grasp_fit,
    heading,
    inverse_planning,
    nearness,
    pointing,
    time_to_contact,
)

LAYOUT = Layout(
    start=np.array([0.0, 0.0, 0.1]),
    goals=np.array([[0.4, -0.2, 0.1], [0.4, 0.0, 0.1], [0.4, 0.2, 0.1]]),
    widths=np.array([0.03, 0.045, 0.06]),
)


def snippet_of(positions, approach=None, aperture=None, dt: float = 0.1) -> Snippet:
    positions = np.asarray(positions, float)
    k = len(positions)
    return Snippet(
        times=np.arange(k) * dt,
        positions=positions,
        approach=np.tile(DOWN, (k, 1)) if approach is None else np.asarray(approach, float),
        aperture=np.full(k, OPEN) if aperture is None else np.asarray(aperture, float),
    )


def along_x(to: float, steps: int = 5) -> Snippet:
    """From the start straight along x to x = `to`, at 0.1 m/s."""
    xs = np.linspace(0.0, to, steps)
    return snippet_of([[x, 0.0, 0.1] for x in xs], dt=(to / (steps - 1)) / 0.1)


def test_nearness_is_the_distance_to_each_goal_in_units_of_5_cm():
    near = nearness(LAYOUT, snippet_of([[0.3, 0.2, 0.1]]))[0]
    assert near == pytest.approx([-np.sqrt(0.17) / 0.05, -np.sqrt(0.05) / 0.05, -2.0])


def test_heading_is_the_angle_to_each_goal_in_units_of_ten_degrees():
    read = heading(LAYOUT, along_x(0.2), window=0.5)[-1]  # at x = 0.2, heading +x
    assert read == pytest.approx([-4.5, 0.0, -4.5])
    assert heading(LAYOUT, snippet_of([[0.1, 0, 0.1]] * 3), window=0.5)[-1] == pytest.approx(0)


def test_time_to_contact_is_distance_over_closing_speed_in_half_seconds():
    read = time_to_contact(LAYOUT, along_x(0.2), window=0.5)[-1]  # 0.1 m/s along x
    side = np.sqrt(0.08) / (0.1 * 0.2 / np.sqrt(0.08)) / 0.5  # 4 s: closing at 0.0707 m/s
    assert read == pytest.approx([-side, -4.0, -side])
    backward = along_x(0.2).positions[::-1]
    away = time_to_contact(LAYOUT, snippet_of(backward, dt=0.5), window=0.5)[-1]
    assert away == pytest.approx([-10.0] * 3)  # closing on none: the cap


def test_pointing_reads_the_distance_from_the_approach_ray_once_the_gripper_tilts():
    hand = np.array([0.2, 0.0, 0.3])
    axis = (LAYOUT.goals[2] - hand) / np.linalg.norm(LAYOUT.goals[2] - hand)  # 54.7 deg tilt
    read = pointing(LAYOUT, snippet_of([hand], approach=[axis]))[0]
    assert read[2] == pytest.approx(0.0, abs=1e-9)
    assert read[1] == pytest.approx(-np.sqrt(0.08 / 3) / 0.05)  # 0.163 m off the ray
    upright = pointing(LAYOUT, snippet_of([hand]))[0]
    assert upright == pytest.approx([0.0, 0.0, 0.0])  # straight down points nowhere


def test_grasp_fit_prefers_the_object_the_opening_just_fits_and_refuses_wider_ones():
    read = grasp_fit(LAYOUT, snippet_of([[0.2, 0, 0.1]], aperture=[0.05]))[0]
    assert read == pytest.approx([-2.0, -0.5, -6.0])
    assert grasp_fit(LAYOUT, snippet_of([[0.2, 0, 0.1]]))[0] == pytest.approx([0, 0, 0])


def test_inverse_planning_adds_up_the_progress_of_each_step_and_forgets_old_ones():
    motion = along_x(0.2, steps=3)  # two steps of 0.1 m, 1 s apart
    lasting = inverse_planning(LAYOUT, motion, memory=1e9, horizon=0.0, window=0.5)[-1]
    start, end = np.sqrt(0.16 + 0.04), np.sqrt(0.04 + 0.04)
    assert lasting == pytest.approx([(start - end) / 0.02, 10.0, (start - end) / 0.02])
    forgetful = inverse_planning(LAYOUT, motion, memory=1.0, horizon=0.0, window=0.5)[-1]
    assert forgetful[1] == pytest.approx(5.0 * np.exp(-1.0) + 5.0)
    ahead = inverse_planning(LAYOUT, motion, memory=1e9, horizon=1.0, window=1.0)[-1]
    assert ahead[1] == pytest.approx(10.0 + 0.1 / 0.02)  # 1 s more at 0.1 m/s


@pytest.mark.parametrize("rule, level", [("threshold", 0.6), ("margin", 0.2)])
def test_answers_sum_to_one_with_the_lapse_as_a_floor_and_not_sure_when_torn(rule, level):
    observer = OutsideObserver("nearness", 3.0, rule, level, 0.04, {"nearness": 1.0})
    torn = snippet_of([[0.4, 0.1, 0.1]])  # halfway between goals 1 and 2
    clear = snippet_of([[0.4, 0.2, 0.1]])  # at goal 2
    for motion in (torn, clear):
        p = observer.distributions(LAYOUT, motion)[0]
        assert p.sum() == pytest.approx(1.0) and p.min() >= 0.01 - 1e-12
    assert observer.distributions(LAYOUT, torn)[0][-1] > 0.9
    assert observer.distributions(LAYOUT, clear)[0].argmax() == 2


def test_each_family_is_drawn_the_same_from_the_same_seed_and_within_its_ranges():
    for family in FAMILIES:
        first, again = draw_outside(5, 0, family), draw_outside(5, 0, family)
        assert [o.describe() for o in first] == [o.describe() for o in again]
        for o in first:
            assert sum(o.mix.values()) == pytest.approx(1.0)
            assert 1.0 <= o.beta <= 10.0 and 0.0 <= o.lapse <= 0.08
            assert (family == "mixture") == (len(o.mix) > 1)
    with pytest.raises(ValueError, match="unknown observer family"):
        draw_outside(1, 0, "telepathy")
