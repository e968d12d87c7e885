"""The simulated side: PyBullet world, scenes, simulated users, the study and a Gym env."""

import gymnasium

ENV_ID = "AssistiveReach-v0"

if ENV_ID not in gymnasium.registry:
    gymnasium.register(id=ENV_ID, entry_point="sim.env:AssistiveReachEnv")
