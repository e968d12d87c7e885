"""What an episode cost the user and how much the robot did, from its demo's columns: the
figures besides time that shared-autonomy studies report and that users' preferences hinge
on (Javdani et al., IJRR 2018), for every mode alike.

    input_integral    m, the integral of |u| dt over the user's linear input: how far they
                      asked the hand to go
    idle_s            s, ticks with no input (|u| below IDLE_SPEED, no turn asked either)
                      while the hand was at no goal's grasp
    disagreement_rad  the mean angle between the user's linear input and the command's, over
                      the ticks where both move
    robot_share       the fraction of the command's linear motion the robot contributed:
                      sum |robot| / sum (|robot| + |command - robot|)

The robot's part of a command is the demo's `robot_twist`; demos recorded before it was kept
were blended, and theirs is alpha P = command - (1 - alpha) u.
"""

from __future__ import annotations

import numpy as np

from learners.base.goals import SUCCESS_ANGLE, SUCCESS_DISTANCE, GoalSet

IDLE_SPEED = 0.005  # m/s: slower linear input is none (the predictor's idle speed)
IDLE_TURN = 0.02  # rad/s: the same for a turn
EFFORT_FIGURES = ("input_integral", "idle_s", "disagreement_rad", "robot_share")


def at_a_grasp(goals: GoalSet, positions: np.ndarray, quats: np.ndarray) -> np.ndarray:
    """Per pose (T,), whether the hand is at some goal's grasp (closing there takes it)."""
    positions = np.asarray(positions, dtype=float).reshape(-1, 3)
    quats = np.asarray(quats, dtype=float).reshape(-1, 4)
    offsets = positions[:, None, :] - goals.positions[None]
    near = np.einsum("tnk,tnk->tn", offsets, offsets) <= SUCCESS_DISTANCE**2
    turned = 2.0 * np.arccos(np.minimum(1.0, np.abs(quats @ goals.quats.T)))
    return np.any(near & (turned <= SUCCESS_ANGLE), axis=1)


def effort(
    dt: np.ndarray,
    user: np.ndarray,
    command: np.ndarray,
    alpha: np.ndarray,
    robot: np.ndarray | None,
    at_goal: np.ndarray,
) -> dict[str, float]:
    """The figures above for one episode's ticks: each tick's dt (T,), the user's twist and
    the command (T, 6), alpha (T,), the robot's part (T, 6; None: alpha P, blended) and
    whether the hand was at a grasp then (T,)."""
    dt = np.asarray(dt, dtype=float).reshape(-1)
    user = np.asarray(user, dtype=float).reshape(-1, 6)
    command = np.asarray(command, dtype=float).reshape(-1, 6)
    if robot is None:
        robot = command - (1.0 - np.asarray(alpha, dtype=float).reshape(-1, 1)) * user
    robot = np.asarray(robot, dtype=float).reshape(-1, 6)
    speed = np.linalg.norm(user[:, :3], axis=1)
    turning = np.linalg.norm(user[:, 3:], axis=1)
    sent = np.linalg.norm(command[:, :3], axis=1)
    idle = (speed < IDLE_SPEED) & (turning < IDLE_TURN) & ~np.asarray(at_goal, dtype=bool)
    both = (speed >= IDLE_SPEED) & (sent >= IDLE_SPEED)
    # the angle as atan2(|u x c|, u . c): exact near 0, where arccos of the cosine is not
    across = np.linalg.norm(np.cross(user[both, :3], command[both, :3]), axis=1)
    along = np.einsum("ti,ti->t", user[both, :3], command[both, :3])
    mine = np.linalg.norm(robot[:, :3], axis=1)
    theirs = np.linalg.norm(command[:, :3] - robot[:, :3], axis=1)
    total = float(np.sum((mine + theirs) * dt))
    return {
        "input_integral": float(np.sum(speed * dt)),
        "idle_s": float(np.sum(dt[idle])),
        "disagreement_rad": float(np.mean(np.arctan2(across, along))) if both.any() else 0.0,
        "robot_share": float(np.sum(mine * dt)) / total if total > 0.0 else 0.0,
    }


def demo_effort(demo: dict, goals: GoalSet) -> dict[str, float]:
    """`effort` of a demo (the wire's `assist.demo/1` columns, or a stored one's arrays)."""
    ticks = int(demo["ticks"])
    if not ticks:
        return dict.fromkeys(EFFORT_FIGURES, 0.0)
    dt = demo.get("tick_dt")
    dt = np.full(ticks, float(demo["dt"])) if dt is None else dt
    return effort(
        dt,
        demo["user_twist"],
        demo["command_twist"],
        demo["alpha"],
        demo.get("robot_twist"),
        at_a_grasp(goals, demo["position"], demo["orientation"]),
    )
