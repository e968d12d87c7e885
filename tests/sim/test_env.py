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
