import numpy as np
import pytest

from bench.training import episodes_to_halve
from learners.coaching import episode_feedback
from learners.features import DEFAULT_WEIGHTS
from learners.goal_learning import predictor_for
from sim.episode import run_episode
from sim.learning_users import (
    FEEDBACK_STEP,
    TRIAL_STEP,
    sample_learning_user,
    straightened,
)
from sim.world import open_world
from tests.helpers import assistant


def test_a_style_pulls_a_routes_corners_toward_the_straight_line():
    start = np.zeros(3)
    route = [np.array([0.4, 0.0, 0.0]), np.array([0.4, 0.3, 0.0])]
    assert all(
        np.allclose(a, b) for a, b in zip(straightened(route, start, 1.0), route, strict=True)
    )
    straight = straightened(route, start, 0.0)
    # the corner is 0.4 of the 0.7 walked: on the line at that fraction
    assert np.allclose(straight[0], (0.4 / 0.7) * route[1]) and np.allclose(straight[1], route[1])
    half = straightened(route, start, 0.5)
    assert np.allclose(half[0], 0.5 * (straight[0] + route[0]))


def feedback(kind: str) -> dict:
    return {"tip_kind": kind}


def test_feedback_straightens_the_route_by_the_users_adaptability_and_stubborn_users_keep_theirs():
    quick = sample_learning_user("axis", 0.8, np.random.default_rng(3))
    quick.rng = np.random.default_rng(0)  # its first draw is no misreading (0.64 > 0.2)
    quick.learn_from_feedback(feedback("late"))
    assert quick.style == pytest.approx(1.0 - 0.8 * FEEDBACK_STEP)
    quick.learn_from_feedback(feedback("clear"))  # what worked is kept
    assert quick.style == pytest.approx(1.0 - 0.8 * FEEDBACK_STEP)
    stubborn = sample_learning_user("detour", 0.0, np.random.default_rng(3))
    for _ in range(5):
        stubborn.learn_from_feedback(feedback("sure_wrong"))
        stubborn.learn_from_outcome(3.0, 0.4)
    assert stubborn.style == 1.0


def test_without_feedback_a_trial_is_kept_only_if_it_felt_better():
    scene = open_world(10, "easy")
    try:
        user = sample_learning_user("axis", 1.0, np.random.default_rng(3))
        dt = scene.control_dt
        user.episode(scene.scene, 0, 1, dt, trial=True)
        assert user.trying == 1.0  # no outcome felt yet: nothing to compare a trial with
        user.learn_from_outcome(8.0, 0.4)
        user.episode(scene.scene, 0, 1, dt, trial=True)
        assert user.trying == pytest.approx(1.0 - TRIAL_STEP)  # down: the only way from 1
        user.learn_from_outcome(30.0, 0.4)  # far slower: dropped
        assert user.style == 1.0
        user.episode(scene.scene, 0, 1, dt, trial=True)
        user.learn_from_outcome(2.0, 0.4)  # far faster: kept
        assert user.style == pytest.approx(1.0 - TRIAL_STEP)
    finally:
        scene.close()


def test_a_user_who_follows_the_feedback_gets_read_earlier():
    world = open_world(10, "easy")
    try:
        scene = world.scene
        predictor = predictor_for(scene, DEFAULT_WEIGHTS, learned=False)

        def t_c(user, goal: int, seed: int) -> float:
            person = user.episode(scene, goal, seed, world.control_dt, trial=False)
            demo = run_episode(world, assistant(world, "timid"), person)
            report = episode_feedback(demo, goal, predictor, predictor, [])
            return report, report["reference"]["settled_at"]

        user = sample_learning_user("axis", 1.0, np.random.default_rng(5))
        before = [t_c(user, goal, 7)[1] for goal in (0, 1, 4)]
        for goal in (0, 1, 4, 0, 1):
            report, _ = t_c(user, goal, 8)
            user.learn_from_feedback(report)
        after = [t_c(user, goal, 7)[1] for goal in (0, 1, 4)]
        assert user.style < 0.5
        assert np.mean(after) < 0.5 * np.mean(before)
    finally:
        world.close()


def test_episodes_to_halve_reads_a_running_mean():
    assert episodes_to_halve([0.6, 0.5, 0.3, 0.1, 0.1], 0.6) == 4  # (0.5+0.3+0.1)/3 <= 0.3
    assert episodes_to_halve([0.6, 0.6, 0.6], 0.6) == 4  # never: censored
