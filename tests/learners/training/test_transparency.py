import numpy as np
import pytest

from learners.base.geometry import hand_orientation
from learners.base.goals import Goal, GoalSet, Grasp
from learners.intent.evaluation import settled_fraction
from learners.intent.prediction import GoalPredictor
from learners.training.coaching import LATE, tip
from learners.training.transparency import (
    Scores,
    attribution,
    expected_reach,
    replay,
    scores,
    time_weighted_legibility,
)

DT = 0.01
DOWN = hand_orientation(np.array([0.0, 0.0, -1.0]), np.array([0.0, -1.0, 0.0]))


def goal_at(name: str, x: float, y: float) -> Goal:
    return Goal(name, (Grasp(np.array([x, y, 0.1]), DOWN, np.array([0, 0, -1.0])),))


# the true goal ahead and to the left; a distractor straight to the left of the start
GOALS = GoalSet(
    [goal_at("target", 0.6, 0.3), goal_at("decoy", 0.3, 0.3), goal_at("far", 0.6, -0.3)]
)
START = np.array([0.3, 0.0, 0.1])


def demo_through(*corners: np.ndarray, speed: float = 0.1) -> dict:
    """A user's input along straight legs from START through `corners`, at `speed`."""
    positions, twists = [], []
    here = START.copy()
    for corner in corners:
        leg = corner - here
        steps = round(float(np.linalg.norm(leg)) / (speed * DT))
        velocity = leg / (steps * DT)
        for _ in range(steps):
            positions.append(here.copy())
            twists.append(np.concatenate([velocity, np.zeros(3)]))
            here = here + velocity * DT
    ticks = len(positions)
    return {
        "time": np.arange(ticks) * DT + 5.0,  # an episode's clock need not start at 0
        "position": np.array(positions),
        "orientation": np.tile(DOWN, (ticks, 1)),
        "user_twist": np.array(twists),
        "dt": DT,
    }


def test_scores_of_a_belief_by_hand():
    # ticks 0-2 sure of goal 1 (0.8), tick 3 leaning to it (0.5), then goal 0 on top
    posterior = np.array(
        [[0.1, 0.8, 0.1]] * 3 + [[0.4, 0.5, 0.1]] + [[0.6, 0.3, 0.1]] * 6, dtype=float
    )
    s = scores(posterior, 0)
    assert s.settled_at == pytest.approx(0.4)
    weights = np.arange(10, 0, -1)
    expected = (0.1 * weights[:3].sum() + 0.4 * weights[3] + 0.6 * weights[4:].sum()) / 55
    assert s.legibility == pytest.approx(expected)
    assert s.confidently_wrong == pytest.approx(0.3)
    assert s.right == pytest.approx(0.6)
    assert settled_fraction(np.array([True, True])) == 0.0
    assert settled_fraction(np.array([False, True, True, True])) == 0.25
    assert settled_fraction(np.array([True, False])) == 1.0
    assert time_weighted_legibility(np.ones(7)) == pytest.approx(1.0)
    with pytest.raises(ValueError):
        scores(posterior, 3)


def test_a_straight_reach_is_read_at_once_an_axis_reach_late_a_decoy_first_reach_wrongly():
    predictor = GoalPredictor(GOALS)
    target, decoy = GOALS.positions[0], GOALS.positions[1]
    straight = scores(replay(predictor, demo_through(target)), 0)
    along_y_first = scores(replay(predictor, demo_through(np.array([0.3, 0.3, 0.1]), target)), 0)
    decoy_first = scores(replay(predictor, demo_through(decoy - [0.0, 0.05, 0.0], target)), 0)
    assert straight.settled_at < 0.1 and straight.confidently_wrong == 0.0
    # moving along y first heads for the decoy exactly: wrong, and surely so, until x moves
    assert along_y_first.settled_at > 0.4
    assert decoy_first.confidently_wrong > 0.2
    assert straight.legibility > along_y_first.legibility
    assert straight.legibility > decoy_first.legibility


def test_the_attribution_names_the_motion_and_the_span_that_misled():
    predictor = GoalPredictor(GOALS)
    demo = demo_through(np.array([0.3, 0.3, 0.1]), GOALS.positions[0])  # y for 3 s, then x
    posterior = replay(predictor, demo)
    found = attribution(predictor, demo, posterior, 0)
    assert found is not None
    assert found.wrong_goal == 1 and found.motion == "y"
    assert found.start_s == pytest.approx(0.0, abs=0.05)
    assert 2.0 <= found.end_s <= 3.05 and found.peak_s <= 3.05
    assert found.log_odds > 1.0
    # a straight reach never puts another goal ahead: nothing to attribute
    straight = demo_through(GOALS.positions[0])
    assert attribution(predictor, straight, replay(predictor, straight), 0) is None


def test_the_expected_reach_goes_by_the_pregrasp_to_the_goal_at_the_users_pace():
    predictor = GoalPredictor(GOALS)
    demo = demo_through(np.array([0.3, 0.3, 0.1]), GOALS.positions[0])  # the long way
    reach = expected_reach(predictor, demo, 0)
    target = GOALS.positions[0]
    pregrasp = GOALS.goals[0].grasps[0].pregrasp
    speeds = np.linalg.norm(reach["user_twist"][:, :3], axis=1)
    # the user's pace on every tick but the one that cuts the pregrasp's corner and the last
    assert np.sum(~np.isclose(speeds, 0.1, atol=1e-6)) <= 2 and speeds.max() <= 0.1 + 1e-9
    # a straight line to the pregrasp, then straight in (the route's two legs)
    heading = (pregrasp - START) / np.linalg.norm(pregrasp - START)
    first_leg = reach["user_twist"][: int(0.9 * np.linalg.norm(pregrasp - START) / (0.1 * DT))]
    assert np.allclose(first_leg[:, :3] / 0.1, heading, atol=1e-6)
    end = reach["position"][-1] + reach["user_twist"][-1, :3] * DT
    assert np.linalg.norm(end - target) < 1e-9
    # fewer ticks than the user's detour: about 0.46 m at 0.1 m/s against 0.6 m
    assert len(reach["time"]) < len(demo["time"]) and reach["dt"] == DT
    assert scores(replay(predictor, reach), 0).settled_at < 0.1


def test_a_late_reading_is_blamed_on_the_user_only_where_a_direct_reach_is_read_sooner():
    names = GOALS.names
    clear_scene = Scores(0.0, 0.9, 0.0, 1.0)  # a direct reach is read at once
    same_way = Scores(0.6, 0.4, 0.0, 0.4)  # two objects lie the same way: read late anyway
    user = Scores(0.2 + LATE, 0.5, 0.0, 0.5)
    assert tip(user, clear_scene, None, 0, names)[0] == "late"
    kind, text = tip(user, same_way, None, 0, names)
    assert kind == "clear" and "direct reach" in text
    # a little later than the direct reach is noise, not a habit
    assert tip(Scores(0.1, 0.8, 0.0, 0.9), clear_scene, None, 0, names)[0] == "clear"
    # the hand began at the goal (no expected reach): the thresholds alone
    assert tip(user, None, None, 0, names)[0] == "late"
