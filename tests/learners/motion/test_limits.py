import numpy as np
import pytest

from learners.motion.limits import (
    JointLimits,
    LimitError,
    RateLimiter,
    check_motion,
    merged_window_figures,
    playable_times,
    played_samples,
    time_parameterise,
    window_figures,
)

LIMITS = JointLimits(
    lower=np.array([-1.0, -2.0]),
    upper=np.array([1.0, 2.0]),
    velocity=np.array([2.0, 2.0]),
    acceleration=np.array([10.0, 5.0]),
    jerk=np.array([5000.0, 2500.0]),
)
DT = 1.0 / 240.0


def _run(limiter: RateLimiter, desired, steps: int) -> tuple[np.ndarray, np.ndarray]:
    times, joints = [], []
    for k in range(steps):
        want = desired(k) if callable(desired) else desired
        limiter.step(np.asarray(want, dtype=float), DT)
        times.append(k * DT)
        joints.append(limiter.q.copy())
    return np.array(times), np.array(joints)


def test_the_limiter_follows_what_is_asked_within_every_limit():
    """Velocities flipping sign every 0.1 s, far past the limits: the limiter's positions
    stay within position, velocity, acceleration and jerk, and it gets to the asked speed."""
    rng = np.random.default_rng(0)
    flips = rng.choice([-1.0, 1.0], size=(40, 2)) * 9.0
    limiter = RateLimiter(LIMITS, margin=0.01)
    limiter.reset(np.zeros(2))
    times, joints = _run(limiter, lambda k: flips[k // 24], 40 * 24)
    figures = window_figures(times, joints, LIMITS)
    for name in ("position", "velocity", "acceleration", "jerk"):
        assert figures[f"{name}_violations"] == 0, name
    assert figures["max_velocity_ratio"] > 0.9  # it did not stall
    assert figures["max_acceleration_ratio"] > 0.8


def test_the_limiter_brakes_before_a_position_limit():
    limiter = RateLimiter(LIMITS, margin=0.01)
    limiter.reset(np.array([0.9, 0.0]))
    held = [limiter.step(np.array([2.0, 0.0]), DT) for _ in range(400)]
    assert all(held)
    # it stops about the margin inside (the jerk limit's onset takes a little of it)
    assert LIMITS.upper[0] - 0.02 <= limiter.q[0] <= LIMITS.upper[0] - 0.009
    assert abs(limiter.v[0]) < 1e-6


def test_a_slow_joint_still_brakes_when_the_other_holds_the_shared_step_back():
    """Joint 1 asks a large change whose jerk limits the shared step; joint 0 runs at a
    limit and must still brake alone in time."""
    limiter = RateLimiter(LIMITS, margin=0.01)
    limiter.reset(np.array([0.5, 0.0]))
    for k in range(600):
        limiter.step(np.array([2.0, 2.0 if (k // 10) % 2 else -2.0]), DT)
        assert limiter.q[0] <= LIMITS.upper[0]


def test_the_hand_acceleration_is_held_where_the_jacobian_is_given():
    jacobian = np.zeros((6, 2))
    jacobian[0] = [0.5, 0.5]
    limiter = RateLimiter(LIMITS, hand_acceleration=(1.0, 10.0))
    limiter.reset(np.zeros(2))
    previous = 0.0
    for _ in range(50):
        limiter.step(np.array([2.0, 2.0]), DT, jacobian)
        speed = float(jacobian[0] @ limiter.v)
        assert (speed - previous) / DT <= 1.0 + 1e-9
        previous = speed


def test_the_window_figures_count_what_passes_a_limit():
    times = np.arange(5) * 0.1
    joints = np.zeros((5, 2))
    joints[2, 0] = 1.5  # past the upper limit, and a spike in every derivative
    figures = window_figures(times, joints, LIMITS)
    assert figures["position_violations"] == 1
    assert figures["max_position_excess_rad"] == pytest.approx(0.5)
    assert figures["velocity_violations"] == 2
    assert figures["max_velocity_ratio"] == pytest.approx(7.5)
    assert figures["acceleration_violations"] == 3
    merged = merged_window_figures([figures, window_figures(times, np.zeros((5, 2)), LIMITS)])
    assert merged["samples"] == 10 and merged["position_violations"] == 1
    assert merged["max_velocity_ratio"] == pytest.approx(7.5)


def test_a_time_parameterised_path_passes_the_check():
    path = np.array([[0.0, 0.0], [0.8, -1.5], [-0.5, 1.5]])
    times, joints = time_parameterise(path, LIMITS, 240.0)
    check_motion(times, joints, LIMITS, "the path")
    np.testing.assert_allclose(joints[0], path[0])
    np.testing.assert_allclose(joints[-1], path[-1])
    slow_times, _ = time_parameterise(path, LIMITS, 240.0, at_least_s=times[-1] + 1.0)
    assert slow_times[-1] >= times[-1] + 1.0


def test_the_check_fails_loudly_and_says_where():
    times = np.arange(4) / 240.0
    joints = np.zeros((4, 2))
    joints[1:, 1] = 0.1  # a step: 24 rad/s on joint 2
    with pytest.raises(LimitError, match="joint 2's velocity"):
        check_motion(times, joints, LIMITS, "a step")
    with pytest.raises(LimitError, match="past a joint limit"):
        check_motion(times, joints + np.array([1.2, 0.0]), LIMITS, "outside")
    with pytest.raises(LimitError, match="position limits"):
        time_parameterise(np.array([[0.0, 0.0], [1.5, 0.0]]), LIMITS, 240.0)


def test_a_played_motion_waits_at_a_limit_rather_than_swing_past_it():
    times = np.linspace(0.0, 1.0, 6)
    joints = np.zeros((6, 2))
    joints[:, 0] = [0.0, 0.6, 1.0, 1.0, 0.6, 0.0]  # at the upper limit for a while
    stamps, samples = played_samples(times, joints, LIMITS, 100.0)
    assert samples[:, 0].max() <= LIMITS.upper[0]
    assert stamps[0] < 0.0 and stamps[-1] > 1.0  # at rest before and after
    np.testing.assert_allclose(samples[:2], joints[[0, 0]])


def test_samples_at_one_time_count_once():
    times = np.array([0.0, 0.1, 0.1, 0.2, 0.3])
    joints = np.zeros((5, 2))
    joints[:, 0] = [0.0, 0.01, 0.01, 0.02, 0.03]
    with np.errstate(all="raise"):
        figures = window_figures(times, joints, LIMITS)
    assert figures["velocity_violations"] == 0
    assert figures["max_velocity_ratio"] == pytest.approx(0.05)


def test_a_motion_that_must_be_shown_is_slowed_only_where_a_joint_swings():
    """Joint 2 swings 1 rad in 0.15 s halfway through a slow 2 s motion (6.7 rad/s against
    2, and kinks its 5 rad/s^2 cannot take): stretched uniformly it would take more than
    twice its duration, and is refused;
    slowed where needed it plays within every limit, its first part at the speed made."""
    times = np.linspace(0.0, 2.0, 41)
    joints = np.zeros((41, 2))
    joints[:, 0] = 0.3 * np.sin(np.pi * times / 4.0)
    joints[:, 1] = np.clip((times - 0.95) / 0.15, 0.0, 1.0)
    with pytest.raises(LimitError, match="joint 2's"):
        playable_times(times, joints, LIMITS, 100.0)
    slowed = playable_times(times, joints, LIMITS, 100.0, where_needed=True)
    stamps, samples = played_samples(slowed, joints, LIMITS, 100.0)
    check_motion(stamps, samples, LIMITS, "the slowed motion")
    assert slowed[-1] < 2.0 * times[-1]
    np.testing.assert_allclose(np.diff(slowed)[3:12], np.diff(times)[3:12])
