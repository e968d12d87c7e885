"""The user seam: what every user of the robot, a person or a simulated one, sees and does.

Each control tick a user is shown an `Observation` (the hand, as the robot's state reports
it, and the robot's belief where the user is shown it) and answers with a `UserInput` (a
twist of the grasp point, and whether to close the gripper), or with nothing: hands off the
device. The simulated strategies (sim/users.py), the keyboard (clients/keyboard.py) and
later the browser and the legibility guessers all implement `Teleoperator`; the in-process
episode (sim/episode.py) and the session runner over Zenoh (clients/runner.py) drive any of
them the same way. (In the spirit of LeRobot's `Teleoperator.get_action()`.)
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from protocols.messages import INPUT


@dataclass(frozen=True)
class Observation:
    """What the user sees at one tick. `belief` is the newest `assist.belief/1` body where
    the user is shown one (None in process, or before the first)."""

    time: float
    position: np.ndarray
    orientation: np.ndarray
    linear_velocity: np.ndarray
    aperture: float = 0.0
    belief: dict | None = None

    @classmethod
    def of_state(cls, state: dict, belief: dict | None = None) -> Observation:
        """From an `assist.state/1` body."""
        return cls(
            state["time"],
            np.array(state["position"]),
            np.array(state["orientation"]),
            np.array(state["linear_velocity"]),
            state["aperture"],
            belief,
        )


@dataclass(frozen=True)
class UserInput:
    """One tick of a user's input: the grasp point's linear (m/s) and angular (rad/s)
    velocity in the robot's base frame, and whether they close the gripper."""

    linear: np.ndarray
    angular: np.ndarray
    close: bool = False

    @property
    def twist(self) -> np.ndarray:
        return np.concatenate([self.linear, self.angular])

    @classmethod
    def still(cls, close: bool = False) -> UserInput:
        return cls(np.zeros(3), np.zeros(3), close)

    def message(
        self, tick: int | None = None, sent_ns: int | None = None, seq: int | None = None
    ) -> bytes:
        """The `assist.input/1` payload (`tick` on the simulated clock; `seq` the client's
        count of its inputs, which keeps its queries in order with them)."""
        body = {
            "linear": np.asarray(self.linear, dtype=float).tolist(),
            "angular": np.asarray(self.angular, dtype=float).tolist(),
            "close": bool(self.close),
        }
        if tick is not None:
            body["tick"] = tick
        if sent_ns is not None:
            body["sent_ns"] = sent_ns
        if seq is not None:
            body["seq"] = seq
        return INPUT.dump(**body)


class Teleoperator(Protocol):
    """A user of the robot: a person at a device, or a simulated one."""

    def act(self, seen: Observation) -> UserInput | None:
        """This tick's input, given what the user sees; None: hands off the device (the
        robot's deadman then holds the arm)."""
        ...
