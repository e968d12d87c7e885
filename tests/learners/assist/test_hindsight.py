import numpy as np
import pytest

from learners.assist.arbitration import arbitration_from_spec, check_spec
from learners.assist.assistance import Assistant, StraightLineP
from learners.assist.hindsight import GoalWays, Hindsight, Ways, expected_q
from learners.assist.policy import TwistLimits, straight_line_p
from learners.base.geometry import hand_orientation
from learners.base.goals import PREGRASP_DISTANCE, Goal, GoalSet, Grasp
from learners.intent.prediction import GoalPredictor

DOWN = np.array([0.0, 0.0, -1.0])
HAND = hand_orientation(DOWN, np.array([0.0, -1.0, 0.0]))
LIMITS = TwistLimits()
DT = 0.01


def goal_set(*centres) -> GoalSet:
    """One top grasp per object, the hand's orientation: nothing to turn."""
    return GoalSet(
        [Goal(f"o{k}", (Grasp(np.array(c, float), HAND, DOWN),)) for k, c in enumerate(centres)]
    )


def ways_after(goals: GoalSet, position: np.ndarray, actions: np.ndarray) -> Ways:
    """The ways left after each action (..., 3) for dt, by hand: far from every approach
    cone, the way is to the pregrasp and then the 10 cm in; nothing to turn."""
    hands = position + actions * DT
    pregrasps = goals.positions - PREGRASP_DISTANCE * DOWN
    distance = np.linalg.norm(hands[..., None, :] - pregrasps, axis=-1) + PREGRASP_DISTANCE
    return Ways(np.stack([distance, np.zeros(distance.shape)]))


def grid(radius: float, step: float) -> np.ndarray:
    axis = np.arange(-radius, radius + step / 2, step)
    actions = np.stack(np.meshgrid(axis, axis, axis, indexing="ij"), -1).reshape(-1, 3)
    return actions[np.linalg.norm(actions, axis=1) <= radius + 1e-12]


@pytest.mark.parametrize(
    "centres, posterior, user",
    [
        ([[0.5, 0.2, 0.05], [0.5, -0.2, 0.05]], [0.7, 0.3], [0.0, 0.0, 0.0]),
        ([[0.5, 0.2, 0.05], [0.5, -0.2, 0.05]], [0.5, 0.5], [0.06, -0.03, 0.0]),
        (
            [[0.6, 0.25, 0.05], [0.4, -0.2, 0.05], [0.7, 0.0, 0.1]],
            [0.2, 0.5, 0.3],
            [0.0, 0.05, 0.0],
        ),
        # the cap binds: the user's input and the robot's together are past P's speed
        (
            [[0.6, 0.25, 0.05], [0.4, -0.2, 0.05], [0.7, 0.0, 0.1]],
            [0.1, 0.1, 0.8],
            [0.15, 0.0, -0.1],
        ),
    ],
)
def test_the_action_minimises_the_expected_q_as_a_search_over_actions_finds(
    centres, posterior, user
):
    goals = goal_set(*centres)
    position = np.array([0.2, 0.0, 0.45])
    posterior, user = np.array(posterior), np.array(user)
    twist = np.concatenate([user, np.zeros(3)])
    command, robot = Hindsight().act(GoalWays(goals)(position, HAND), posterior, twist, LIMITS)
    radius = max(LIMITS.linear_speed, float(np.linalg.norm(user)))
    step = 0.004
    actions = grid(radius, step)

    def q(a):
        six = np.concatenate([a, np.zeros((*a.shape[:-1], 3))], axis=-1)
        return expected_q(posterior, ways_after(goals, position, a), six, twist, DT)

    searched = q(actions)
    best = actions[np.argmin(searched)]
    assert q(command[:3]) <= searched.min() + 1e-9  # no action searched does better
    assert np.linalg.norm(command[:3] - best) <= 2 * step  # and the search's best is by it
    assert np.linalg.norm(command[:3]) <= radius + 1e-12
    np.testing.assert_allclose(command[3:], 0.0, atol=1e-12)  # nothing to turn, none asked
    # the user's part of the command is their own input (scaled with it onto the cap)
    np.testing.assert_allclose(np.cross(command[:3] - robot[:3], user), 0.0, atol=1e-12)


def test_with_all_belief_on_one_goal_it_acts_for_that_goal_alone():
    goals = goal_set([0.5, 0.2, 0.05], [0.5, -0.2, 0.05], [0.7, 0.0, 0.1])
    position, user = np.array([0.25, 0.05, 0.4]), np.array([0.03, 0.0, -0.02, 0.0, 0.0, 0.1])
    ways = GoalWays(goals)(position, HAND)
    for goal in range(3):
        sure = np.eye(3)[goal]
        alone = goal_set(goals.positions[goal])
        expected, _ = Hindsight().act(GoalWays(alone)(position, HAND), np.ones(1), user, LIMITS)
        command, _ = Hindsight().act(ways, sure, user, LIMITS)
        np.testing.assert_allclose(command, expected)
        # with no input, nothing to turn and far from the grasp, it goes as P does
        still, _ = Hindsight().act(ways, sure, np.zeros(6), LIMITS)
        p = straight_line_p(position, HAND, goals.grasp(goal, 0), LIMITS)
        np.testing.assert_allclose(still, p, atol=1e-12)


def test_with_a_symmetric_two_goal_belief_it_moves_along_the_bisector():
    goals = goal_set([0.5, 0.2, 0.05], [0.5, -0.2, 0.05])
    position = np.array([0.2, 0.0, 0.4])
    command, _ = Hindsight().act(
        GoalWays(goals)(position, HAND), np.array([0.5, 0.5]), np.zeros(6), LIMITS
    )
    pregrasps = goals.positions - PREGRASP_DISTANCE * DOWN
    toward = (pregrasps - position) / np.linalg.norm(pregrasps - position, axis=1)[:, None]
    bisector = toward.sum(0) / np.linalg.norm(toward.sum(0))
    assert abs(command[1]) < 1e-12  # neither side
    np.testing.assert_allclose(command[:3] / np.linalg.norm(command[:3]), bisector, atol=1e-12)
    # before it knows which, it goes toward both: two objects on the left, it moves left
    left = goal_set([0.5, 0.3, 0.05], [0.4, 0.35, 0.05], [0.5, -0.3, 0.05])
    early, _ = Hindsight().act(
        GoalWays(left)(position, HAND), np.array([0.4, 0.4, 0.2]), np.zeros(6), LIMITS
    )
    assert early[1] > 0.05


def test_a_far_goal_s_turn_waits_and_a_near_one_s_does_not():
    turned = hand_orientation(DOWN, np.array([1.0, 0.0, 0.0]))  # a quarter turn from HAND
    far = GoalSet([Goal("far", (Grasp(np.array([0.7, 0.3, 0.05]), turned, DOWN),))])
    near = GoalSet([Goal("near", (Grasp(np.array([0.3, 0.0, 0.05]), turned, DOWN),))])
    position = np.array([0.3, 0.0, 0.155])  # just above the near one's pregrasp
    for goals, slow in ((far, True), (near, False)):
        command, _ = Hindsight().act(
            GoalWays(goals)(position, HAND), np.ones(1), np.zeros(6), LIMITS
        )
        turn = np.linalg.norm(command[3:])
        assert (turn < 0.5 * LIMITS.angular_speed) == slow, (goals.names, turn)


def test_the_assistant_s_tick_chooses_hindsight_and_p_is_not_asked():
    goals = goal_set([0.5, 0.2, 0.05], [0.5, -0.2, 0.05])

    class NoP(StraightLineP):
        def __call__(self, *args):
            raise AssertionError("hindsight does not ask P")

    assistant = Assistant(GoalPredictor(goals), arbitration_from_spec("hindsight:0.5"), NoP(goals))
    reference = GoalPredictor(goals)
    position, user = np.array([0.3, 0.0, 0.3]), np.array([0.05, 0.05, -0.02, 0.0, 0.0, 0.0])
    for _ in range(20):
        step = assistant.step(position, HAND, user, DT)
        posterior = reference.update(position, HAND, user[:3], user[3:], DT)
        ways = GoalWays(goals)(position, HAND)
        expected, robot = Hindsight("hindsight:0.5", 0.5).act(ways, posterior, user, LIMITS)
        np.testing.assert_array_equal(step.posterior, posterior)
        np.testing.assert_allclose(step.twist, expected)
        np.testing.assert_allclose(step.robot, robot)
        mine, theirs = np.linalg.norm(robot[:3]), np.linalg.norm(expected[:3] - robot[:3])
        assert step.alpha == pytest.approx(mine / (mine + theirs))
        assert step.confidence == posterior.max()
        position = position + DT * step.twist[:3]


@pytest.mark.parametrize(
    "spec, message",
    [
        ("hindsight:2", "gain must be in"),
        ("hindsight:0", "gain must be in"),
        ("hindsight:nan", "gain must be in"),
        ("hindsight:fast", "must be a number"),
        ("hindsight:0.5:1", "hindsight's spec is"),
        ("hindsight:yield", "does not yield"),
    ],
)
def test_bad_hindsight_specs_are_refused(spec, message):
    with pytest.raises(ValueError, match=message):
        check_spec(spec)


def test_hindsight_specs_name_what_assisted():
    assert arbitration_from_spec("hindsight") == Hindsight()
    assert arbitration_from_spec("hindsight:0.4").name == "hindsight:0.4"
    assert arbitration_from_spec("hindsight:0.4").gain == 0.4


def test_where_the_predictor_knows_the_obstacles_the_way_is_the_route_s():
    from learners.base.scene import Box
    from learners.intent.features import DEFAULT_WEIGHTS
    from learners.intent.routes import RouteCost, segments_hit

    goals = goal_set([0.6, 0.0, 0.05])
    wall = Box("wall", np.array([0.45, 0.0, 0.15]), np.array([0.02, 0.2, 0.15]))
    position = np.array([0.3, 0.0, 0.2])
    straight = GoalWays(goals)(position, HAND)
    routed = GoalWays(goals, RouteCost(DEFAULT_WEIGHTS, goals, (wall,)))(position, HAND)
    assert routed.left[0, 0] > straight.left[0, 0] + 0.05  # the way past the wall is longer
    ahead = position + 0.1 * routed.unit[0, 0]
    assert not segments_hit(position[None], ahead[None], wall, 0.0)[0]  # not into the wall
    assert segments_hit(position[None], (position + 0.2 * straight.unit[0, 0])[None], wall, 0.0)[0]
