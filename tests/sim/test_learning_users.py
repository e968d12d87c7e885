import numpy as np
import pytest

from bench.training import episodes_to_halve
from learners.costs.goal_learning import predictor_for
from learners.intent.features import DEFAULT_WEIGHTS
from learners.training.coaching import episode_feedback
from sim import learning_users
from sim.episode import run_episode
from sim.learning_users import HABIT_AXES, STEP, habit, sample_learning_user, styled_route
from sim.world import open_world
from tests.helpers import assistant


def test_a_uniform_style_pulls_a_routes_corners_toward_the_straight_line():
    start = np.zeros(3)
    route = [np.array([0.4, 0.0, 0.0]), np.array([0.4, 0.3, 0.0])]
    kept = styled_route(route, start, habit(1.0))
    assert all(np.allclose(a, b) for a, b in zip(kept, route, strict=True))
    straight = styled_route(route, start, habit(0.0))
    # the corner is 0.4 of the 0.7 walked: on the line at that fraction
    assert np.allclose(straight[0], (0.4 / 0.7) * route[1]) and np.allclose(straight[1], route[1])
    half = styled_route(route, start, habit(0.5))
    assert np.allclose(half[0], 0.5 * (straight[0] + route[0]))


def test_an_aspect_keeps_only_its_own_axis_of_a_corners_offset():
    start = np.zeros(3)
    axis_route = [np.array([0.4, 0.0, 0.0]), np.array([0.4, 0.3, 0.0])]
    spread_y = styled_route(axis_route, start, {**habit(), "y": 0.0})
    on_line = (0.4 / 0.7) * axis_route[1]
    assert np.allclose(spread_y[0], [0.4, on_line[1], 0.0])  # y along with x, x as before
    detour = [np.array([0.1, 0.3, 0.0]), np.array([0.4, 0.4, 0.0])]  # off (-0.1, 0.1) mid-way
    assert np.allclose(styled_route(detour, start, {**habit(), "x": 0.0})[0], [0.2, 0.3, 0.0])
    assert np.allclose(styled_route(detour, start, {**habit(), "z": 0.0})[0], detour[0])


def late(motion: str | None) -> dict:
    return {"tip_kind": "late", "attribution": None if motion is None else {"motion": motion}}


CLEAR = {"tip_kind": "clear", "attribution": None}


def test_the_tip_names_the_change_and_the_outcome_decides_whether_it_is_kept(monkeypatch):
    monkeypatch.setattr(learning_users, "MISREAD", 0.0)
    user = sample_learning_user("axis", 0.8, np.random.default_rng(3))
    user.learn(8.0, 0.4, late("y"))  # the first outcome felt: the aspiration
    assert user.trial == ("y", pytest.approx(1.0 - 0.8 * STEP)) and user.style == habit()
    assert user.playing()["y"] == pytest.approx(0.8) and user.playing()["x"] == 1.0
    user.learn(2.0, 0.4, CLEAR)  # far faster: the change is kept; clear: nothing new to try
    assert user.style == {**habit(), "y": pytest.approx(0.8)} and user.trial is None
    user.learn(3.0, 0.4, late("x"))
    assert user.trial == ("x", pytest.approx(0.8))
    user.learn(60.0, 0.4, late("turn"))  # far slower: dropped; the turn is done at the object
    assert user.style["x"] == 1.0 and user.trial is None
    user.learn(3.0, 0.4, late(None))  # a report that names no motion: nothing to change
    assert user.trial is None and user.trials == 2


def test_a_misread_tip_goes_the_other_way_and_a_step_stops_at_the_habit(monkeypatch):
    monkeypatch.setattr(learning_users, "MISREAD", 1.0)
    user = sample_learning_user("detour", 1.0, np.random.default_rng(3))
    user.style["y"] = 0.5
    user.learn(8.0, 0.4, late("y"))
    assert user.trial == ("y", pytest.approx(0.5 + STEP))
    user.learn(8.0, 0.4, late("x"))
    assert user.trial == ("x", 1.0)


def test_without_a_report_the_change_is_blind_in_aspect_and_way():
    user = sample_learning_user("axis", 1.0, np.random.default_rng(3))
    user.style = habit(0.5)
    tried = set()
    for _ in range(60):
        user.learn(8.0, 0.4, None)
        aspect, value = user.trial
        user.trial = None  # keep the style where it is: only the choices are looked at
        tried.add((aspect, round(value - 0.5, 6)))
    assert tried == {(k, d) for k in "xyz" for d in (-STEP, STEP)}


def test_a_stubborn_user_runs_the_loop_and_keeps_their_habit():
    stubborn = sample_learning_user("detour", 0.0, np.random.default_rng(3))
    for k, shown in enumerate([late("x"), late("y"), None, late("z"), None, late("y")]):
        stubborn.learn(8.0 / 2**k, 0.4, shown)  # each episode feels better: each change kept
    assert stubborn.episodes == 6 and stubborn.trials == 6  # a change chosen after each
    assert stubborn.trial == ("y", 1.0) and stubborn.style == habit()


@pytest.mark.slow
def test_following_the_tip_gets_the_user_read_earlier_than_a_change_elsewhere():
    """The coaching's content, checked on the simulator: on every goal of a seeded scene
    where a detour user is not clear, spreading the aspect the report names helps more than
    spreading another."""
    world = open_world(10, "easy")
    try:
        scene = world.scene
        predictor = predictor_for(scene, DEFAULT_WEIGHTS, learned=False)
        user = sample_learning_user("detour", 1.0, np.random.default_rng(5))

        def report(style, goal: int) -> dict:
            user.style = style
            person = user.episode(scene, goal, 7, world.control_dt)
            demo = run_episode(world, assistant(world, "timid"), person)
            return episode_feedback(demo, goal, predictor, predictor, [])

        named, other = [], []
        for goal in range(len(scene.objects)):
            told = report(habit(), goal)
            if told["tip_kind"] == "clear":
                continue
            for aspect in HABIT_AXES["detour"]:
                settled = report({**habit(), aspect: 0.0}, goal)["reference"]["settled_at"]
                (named if aspect == told["attribution"]["motion"] else other).append(settled)
        assert len(named) >= 3 and np.mean(named) < np.mean(other) - 0.2
    finally:
        world.close()


def test_episodes_to_halve_reads_a_running_mean():
    assert episodes_to_halve([0.6, 0.5, 0.3, 0.1, 0.1], 0.6) == 4  # (0.5+0.3+0.1)/3 <= 0.3
    assert episodes_to_halve([0.6, 0.6, 0.6], 0.6) == 4  # never: censored
