"""A Gymnasium environment: reach and grasp one object of a fresh tabletop by twist commands.

    import gymnasium as gym, sim.env
    env = gym.make("AssistiveReach-v0", difficulty="hard")
    obs, info = env.reset(seed=0)

Observation (float32, 48): grasp-point position (3), hand quaternion (4), gripper aperture
(1), positions of up to 8 objects (24, zero-padded), which of those slots hold an object (8),
the target object one-hot (8). Action (7, in [-1, 1]): linear velocity (scaled to 0.25 m/s),
angular velocity (1 rad/s), and close the gripper when the last entry is > 0, which ends the
episode: reward +10 on a successful grasp, -1 otherwise, and -0.01 per step before.

With `arbitration` (any spec the services accept but adaptive: `aggressive`, `ramp:...`,
`hindsight`, ...) the agent is the user of assisted teleoperation: its twist goes through
the one assistance tick (learners/assist/assistance.py, the straight-line P) before the arm
moves, and `info` carries the tick's `posterior`, `predicted` goal, `alpha` and `command`.

    env = gym.make("AssistiveReach-v0", difficulty="hard", arbitration="hindsight")
"""

from __future__ import annotations

from typing import ClassVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from learners.assist.arbitration import arbitration_from_spec
from learners.assist.assistance import Assistant, StraightLineP
from learners.intent.prediction import GoalPredictor
from protocols.messages import SCENE_KINDS
from sim.world import World, open_world

ENV_ID = "AssistiveReach-v0"
MAX_OBJECTS = 8
LINEAR_SCALE = 0.25
ANGULAR_SCALE = 1.0


class AssistiveReachEnv(gym.Env):
    metadata: ClassVar[dict] = {"render_modes": []}

    def __init__(
        self, difficulty: str = "easy", max_steps: int = 3000, arbitration: str | None = None
    ):
        if difficulty not in SCENE_KINDS:
            raise ValueError(f"unknown difficulty {difficulty!r}; choose one of {SCENE_KINDS}")
        self.arbitration = None if arbitration is None else arbitration_from_spec(arbitration)
        self.assistant: Assistant | None = None
        self.difficulty = difficulty
        self.max_steps = max_steps
        size = 3 + 4 + 1 + 3 * MAX_OBJECTS + 2 * MAX_OBJECTS
        # Every entry is a position within reach, a unit quaternion part or a flag.
        self.observation_space = spaces.Box(-2.0, 2.0, (size,), np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, (7,), np.float32)
        self.world: World | None = None
        self.goal = 0
        self.steps = 0

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if self.world is not None:
            self.world.close()
        scene_seed = int(self.np_random.integers(2**31))
        self.world = open_world(scene_seed, self.difficulty)
        self.goal = int(self.np_random.integers(len(self.world.scene.objects)))
        self.steps = 0
        if self.arbitration is not None:
            goals = self.world.scene.goal_set()
            self.assistant = Assistant(GoalPredictor(goals), self.arbitration, StraightLineP(goals))
        return self._observation(), {"goal": self.world.scene.objects[self.goal].name}

    def step(self, action):
        assert self.world is not None, "call reset() first"
        action = np.clip(np.asarray(action, dtype=float), -1.0, 1.0)
        if action.shape != (7,) or not np.all(np.isfinite(action)):
            raise ValueError(f"action must be 7 finite numbers, got {action.tolist()}")
        self.steps += 1
        if action[6] > 0:
            success = self.world.at_grasp(self.goal)
            return self._observation(), 10.0 if success else -1.0, True, False, {"success": success}
        twist = np.concatenate([action[:3] * LINEAR_SCALE, action[3:6] * ANGULAR_SCALE])
        info: dict = {"success": False}
        if self.assistant is not None:
            hand = self.world.hand()
            tick = self.assistant.step(
                hand.position, hand.orientation, twist, self.world.control_dt
            )
            twist = tick.twist
            info.update(
                posterior=tick.posterior.copy(),
                predicted=tick.predicted,
                alpha=tick.alpha,
                command=twist.copy(),
            )
        self.world.apply(twist, close_gripper=False)
        truncated = self.steps >= self.max_steps
        return self._observation(), -0.01, False, truncated, info

    def _observation(self) -> np.ndarray:
        hand = self.world.hand()
        objects = np.zeros((MAX_OBJECTS, 3))
        present = np.zeros(MAX_OBJECTS)
        for i, obj in enumerate(self.world.scene.objects[:MAX_OBJECTS]):
            objects[i] = obj.box.center
            present[i] = 1.0
        target = np.zeros(MAX_OBJECTS)
        target[self.goal] = 1.0
        return np.concatenate(
            [hand.position, hand.orientation, [hand.aperture], objects.ravel(), present, target]
        ).astype(np.float32)

    def close(self) -> None:
        if self.world is not None:
            self.world.close()
            self.world = None


if ENV_ID not in gym.registry:
    gym.register(id=ENV_ID, entry_point="sim.env:AssistiveReachEnv")
