import numpy as np
import pytest

from learners.arbitration import ARBITRATION_MODES
from learners.prediction import GoalPredictor
from sim.episode import run_episode, settled_fraction
from sim.scenes import Box
from sim.users import STRATEGIES, sample_user, segment_hits_box
from sim.world import open_world


@pytest.fixture(scope="module", params=["easy", "hard"])
def world(request):
    w = open_world(7, request.param)
    yield w
    w.close()


@pytest.mark.parametrize("strategy", STRATEGIES)
def test_each_strategy_reaches_its_goal_unassisted(world, strategy):
    predictor = GoalPredictor(world.scene.goal_set())
    rng = np.random.default_rng([7, STRATEGIES.index(strategy)])
    for goal in range(min(3, len(world.scene.objects))):
        params = sample_user(strategy, rng)
        result = run_episode(world, predictor, params, goal, ARBITRATION_MODES["none"], seed=goal)
        assert result.success, (strategy, goal, result)
        assert result.time_s < 30


def test_a_user_who_changes_their_mind_still_gets_there(world):
    predictor = GoalPredictor(world.scene.goal_set())
    params = sample_user("direct", np.random.default_rng(1))
    result = run_episode(world, predictor, params, 0, ARBITRATION_MODES["timid"], 3, decoy=1)
    assert result.success
    assert result.frac_correct < 1.0


def test_unknown_strategy_raises():
    with pytest.raises(ValueError, match="unknown strategy"):
        sample_user("teleport", np.random.default_rng(0))


def test_segment_box_intersection():
    wall = Box("wall", np.array([0.4, 0.0, 0.1]), np.array([0.02, 0.1, 0.1]))
    assert segment_hits_box(np.array([0.2, 0, 0.1]), np.array([0.6, 0, 0.1]), wall, 0.0)
    assert not segment_hits_box(np.array([0.2, 0, 0.4]), np.array([0.6, 0, 0.4]), wall, 0.0)
    assert not segment_hits_box(np.array([0.2, 0.3, 0.1]), np.array([0.6, 0.3, 0.1]), wall, 0.05)


def test_settled_fraction():
    assert settled_fraction(np.array([True, True])) == 0.0
    assert settled_fraction(np.array([False, True, True, True])) == 0.25
    assert settled_fraction(np.array([True, False])) == 1.0
