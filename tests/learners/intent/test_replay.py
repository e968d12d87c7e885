import numpy as np
import pytest

from learners.base.geometry import integrate_angular_velocity
from learners.intent.features import DEFAULT_WEIGHTS
from learners.intent.prediction import GoalPredictor
from learners.intent.replay import EpisodeReplay, beliefs, turned
from sim.scenes import make_scene

DT = 1 / 30


def wandering_demo(scene, rng: np.random.Generator, ticks: int = 150) -> dict:
    """A hand that heads for a goal over the wall, pauses, turns and jitters: every branch
    of the predictor's update (idle, turning, inside an approach, capped) gets exercised."""
    goal = scene.goal_set().goals[0].grasps[0]
    here, quat = scene.start_position.copy(), scene.start_orientation.copy()
    positions, orientations, twists = [], [], []
    for t in range(ticks):
        target = goal.pregrasp if t < ticks // 2 else goal.position
        linear = np.clip((target - here) * 2.0, -0.25, 0.25) + rng.normal(0, 0.02, 3)
        if 40 <= t < 50:
            linear = np.zeros(3)  # idle
        angular = rng.normal(0, 0.3, 3) if t % 7 == 0 else np.zeros(3)
        positions.append(here.copy())
        orientations.append(quat.copy())
        twists.append(np.concatenate([linear, angular]))
        here = here + linear * DT
    return {
        "position": np.array(positions),
        "orientation": np.array(orientations),
        "user_twist": np.array(twists),
        "dt": DT,
    }


def live_beliefs(scene, demo, weights, routes: bool) -> np.ndarray:
    obstacles = scene.obstacles if routes else None
    predictor = GoalPredictor(scene.goal_set(), weights, obstacles=obstacles)
    out = []
    for p, q, u in zip(demo["position"], demo["orientation"], demo["user_twist"], strict=True):
        out.append(predictor.update(p, q, u[:3], u[3:], DT).copy())
    return np.array(out)


@pytest.mark.parametrize("routes", [True, False])
def test_a_replay_is_the_live_predictor_tick_for_tick_under_every_weight_vector(routes):
    rng = np.random.default_rng(3)
    scene = make_scene(11, "wall")
    demo = wandering_demo(scene, rng)
    weights = np.stack([DEFAULT_WEIGHTS, rng.uniform(0, 1, 7), [0.2, 0.5, 0, 0.3, 1.0, 0.4, 0.8]])
    replayed = EpisodeReplay(scene, demo).posteriors(weights, routes)
    assert replayed.shape == (3, len(demo["position"]), len(scene.objects))
    for v, w in enumerate(weights):
        np.testing.assert_allclose(replayed[v], live_beliefs(scene, demo, w, routes), atol=1e-9)


def test_bad_weights_and_an_empty_episode_are_refused():
    scene = make_scene(11, "wall")
    demo = wandering_demo(scene, np.random.default_rng(0), ticks=5)
    with pytest.raises(ValueError, match="weights"):
        EpisodeReplay(scene, demo).posteriors(np.array([[-1.0, 0, 0, 0, 0, 0, 0]]))
    empty = {**demo, "user_twist": np.zeros((0, 6))}
    with pytest.raises(ValueError, match="ticks"):
        EpisodeReplay(scene, empty)


def test_a_strided_replay_is_the_predictor_fed_each_block_of_input_at_once():
    rng = np.random.default_rng(5)
    scene = make_scene(4, "wall")
    demo = wandering_demo(scene, rng, ticks=61)
    w = rng.uniform(0, 1, 7)
    replay = EpisodeReplay(scene, demo, stride=4)
    replayed = replay.posteriors(w[None])[0]
    predictor = GoalPredictor(scene.goal_set(), w, obstacles=scene.obstacles)
    expected = []
    for start in range(0, 61, 4):
        block = demo["user_twist"][start : start + 4]
        moved = block.sum(axis=0) / len(block)
        expected.append(
            predictor.update(
                demo["position"][start],
                demo["orientation"][start],
                moved[:3],
                moved[3:],
                DT * len(block),
            ).copy()
        )
    np.testing.assert_allclose(replayed, np.array(expected), atol=1e-9)
    assert replay.weights_per_step.tolist() == [4.0] * 15 + [1.0]


def test_a_real_clock_replay_feeds_each_tick_the_dt_it_had_live():
    """Real clock: each tick's measured dt (`tick_dt`) is the one the live belief had; at
    stride 1 the replay is the predictor fed each its own, strided it is fed each block's
    input weighted by its ticks' dts, over their sum."""
    rng = np.random.default_rng(6)
    scene = make_scene(11, "wall")
    demo = wandering_demo(scene, rng, ticks=61)
    tick_dt = rng.uniform(0.004, 0.05, 61)
    demo["tick_dt"] = tick_dt.tolist()
    w = rng.uniform(0, 1, 7)
    predictor = GoalPredictor(scene.goal_set(), w, obstacles=scene.obstacles)
    live = np.array(
        [
            predictor.update(p, q, u[:3], u[3:], dt).copy()
            for p, q, u, dt in zip(
                demo["position"], demo["orientation"], demo["user_twist"], tick_dt, strict=True
            )
        ]
    )
    replay = EpisodeReplay(scene, demo)
    np.testing.assert_allclose(replay.posteriors(w[None])[0], live, atol=1e-9)
    np.testing.assert_allclose(replay.live_beliefs(predictor), live, atol=1e-12)
    one_dt = EpisodeReplay(scene, {**demo, "tick_dt": None}).posteriors(w[None])[0]
    assert np.abs(one_dt - live).max() > 1e-3  # the demo's one dt is not the live belief
    predictor.reset()
    expected = []
    for start in range(0, 61, 4):
        block, dts = demo["user_twist"][start : start + 4], tick_dt[start : start + 4]
        moved = (block * dts[:, None]).sum(axis=0) / dts.sum()
        expected.append(
            predictor.update(
                demo["position"][start], demo["orientation"][start], moved[:3], moved[3:], dts.sum()
            ).copy()
        )
    strided = EpisodeReplay(scene, demo, stride=4).posteriors(w[None])[0]
    np.testing.assert_allclose(strided, np.array(expected), atol=1e-9)
    with pytest.raises(ValueError, match="tick_dt has 60 values for 61 ticks"):
        EpisodeReplay(scene, {**demo, "tick_dt": demo["tick_dt"][1:]})
    with pytest.raises(ValueError, match="dt > 0"):
        EpisodeReplay(scene, {**demo, "tick_dt": [0.0] * 61})


def test_replays_of_different_lengths_and_goal_counts_batch_as_they_run_alone():
    rng = np.random.default_rng(8)
    items = []
    for seed, kind, ticks in ((11, "wall", 90), (2, "easy", 40), (5, "hard", 130)):
        scene = make_scene(seed, kind)
        demo = wandering_demo(scene, rng, ticks=ticks)
        items.append(EpisodeReplay(scene, demo).evidence(rng.uniform(0, 1, (2, 7))))
    assert len({e.log_odds.shape[2] for e in items}) > 1  # different goal counts
    together = beliefs(items)
    for item, batched in zip(items, together, strict=True):
        np.testing.assert_allclose(batched, beliefs([item])[0], atol=1e-12)
        assert batched.shape == item.log_odds.shape
        np.testing.assert_allclose(batched.sum(axis=2), 1.0)


def test_turning_many_steps_at_once_is_turning_each():
    rng = np.random.default_rng(4)
    quats = rng.normal(size=(50, 4))
    quats /= np.linalg.norm(quats, axis=1, keepdims=True)
    angular = rng.normal(0, 1.0, (50, 3))
    angular[::7] = 0.0  # no turn: the small-angle branch
    dt = np.full(50, DT)
    expected = [integrate_angular_velocity(q, w, DT) for q, w in zip(quats, angular, strict=True)]
    np.testing.assert_allclose(turned(quats, angular, dt), np.array(expected), atol=1e-14)
