import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import sim.env


@pytest.mark.parametrize("difficulty", ["easy", "hard"])
def test_registered_env_passes_the_checker(difficulty):
    env = gym.make(sim.env.ENV_ID, difficulty=difficulty)
    try:
        check_env(env.unwrapped, skip_render_check=True)
    finally:
        env.close()


def test_closing_the_gripper_ends_the_episode():
    env = gym.make(sim.env.ENV_ID)
    try:
        obs, info = env.reset(seed=3)
        assert obs.shape == (48,) and "goal" in info
        _, reward, terminated, truncated, info = env.step(
            np.array([0, 0, 0, 0, 0, 0, 1.0], np.float32)
        )
        assert terminated and not truncated and reward == -1.0 and not info["success"]
    finally:
        env.close()


@pytest.mark.parametrize("arbitration", ["aggressive", "hindsight"])
def test_an_assisted_env_steps_the_assistance_tick(arbitration):
    env = gym.make(sim.env.ENV_ID, difficulty="easy", arbitration=arbitration)
    try:
        obs, info = env.reset(seed=5)
        target = obs[8 : 8 + 24].reshape(8, 3)[int(np.argmax(obs[-8:]))]
        moved = []
        for _ in range(60):  # toward the target, from above
            toward = (target + np.array([0, 0, 0.15]) - obs[:3]) / 0.25
            action = np.concatenate([np.clip(toward, -1, 1), np.zeros(4)]).astype(np.float32)
            obs, _, _, _, info = env.step(action)
            moved.append(np.linalg.norm(info["command"][:3] - action[:3] * sim.env.LINEAR_SCALE))
        assert info["posterior"].shape == (int(obs[32:40].sum()),)
        assert 0.0 <= info["alpha"] <= 1.0 and max(moved) > 1e-3  # the robot took part
    finally:
        env.close()


def test_an_env_refuses_an_arbitration_it_cannot_run():
    with pytest.raises(ValueError, match="gain must be in"):
        sim.env.AssistiveReachEnv(arbitration="hindsight:7")
