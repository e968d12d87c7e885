"""One assisted episode: a simulated user steers, the robot predicts, arbitrates and blends.

Every tick (100 Hz): the user looks at the hand and gives a twist; the predictor folds that
*input* into its belief; arbitration turns the belief's confidence into alpha; the robot
executes (1 - alpha) U + alpha P, with P the straight-line twist toward the predicted goal's
nearest grasp. The episode ends when the user closes the gripper, or at the time limit.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from learners.arbitration import Arbitration, blend
from learners.goals import grasped_goal
from learners.policy import closest_grasp, straight_line_prediction
from learners.prediction import GoalPredictor
from sim.users import SimulatedUser, UserParams
from sim.world import World


@dataclass
class Trace:
    """What happened at each tick, kept for plots."""

    time: np.ndarray
    position: np.ndarray
    p_true: np.ndarray
    correct: np.ndarray


@dataclass
class EpisodeResult:
    success: bool
    time_s: float
    frac_correct: float
    settled_at: float
    ticks: int
    trace: Trace | None = None


def settled_fraction(correct: np.ndarray) -> float:
    """Fraction of the motion after which the prediction is right and stays right
    (0 if it was never wrong, 1 if it is wrong at the end)."""
    if len(correct) == 0:
        return 1.0
    wrong = np.flatnonzero(~correct)
    if len(wrong) == 0:
        return 0.0
    return float(wrong[-1] + 1) / len(correct)


def run_episode(
    world: World,
    predictor: GoalPredictor,
    params: UserParams,
    goal: int,
    arbitration: Arbitration,
    seed: int,
    decoy: int | None = None,
    max_time: float = 40.0,
    keep_trace: bool = False,
    realtime: bool = False,
    prediction=None,
) -> EpisodeResult:
    """`prediction(goal, position, orientation, joints) -> twist` replaces the straight-line P
    (sim.planning.PlannedPrediction: P from the trajectory optimiser)."""
    world.reset()
    predictor.reset()
    if prediction is not None and hasattr(prediction, "reset"):
        prediction.reset()
    rng = np.random.default_rng(seed)
    user = SimulatedUser(params, world.scene, goal, rng, world.control_dt, decoy=decoy)
    dt = world.control_dt
    max_ticks = round(max_time / dt)
    correct = np.zeros(max_ticks, dtype=bool)
    times, positions, p_true = [], [], []
    closed = False
    ticks = 0
    started = time.perf_counter()
    for ticks in range(max_ticks):
        if realtime:  # so a person watching the GUI sees the motion at its real speed
            time.sleep(max(0.0, world.time - (time.perf_counter() - started)))
        hand = world.hand()
        command = user.act(world.time, hand.position, hand.orientation, hand.linear_velocity)
        if command.close:
            closed = True
            break
        posterior = predictor.update(
            hand.position, hand.orientation, command.linear, command.angular, dt
        )
        predicted = int(np.argmax(posterior))
        alpha = arbitration.alpha(arbitration.confidence_of(posterior))
        twist = command.twist
        if alpha > 0.0:
            if prediction is None:
                grasp = closest_grasp(predictor.goals, predicted, hand.position, hand.orientation)
                p = straight_line_prediction(hand.position, hand.orientation, grasp)
            else:
                p = prediction(predicted, hand.position, hand.orientation, world.joint_positions())
            twist = blend(twist, p, alpha)
        world.apply(twist, close_gripper=False)
        correct[ticks] = predicted == goal
        if keep_trace:
            times.append(world.time)
            positions.append(hand.position)
            p_true.append(posterior[goal])
    else:
        ticks = max_ticks
    correct = correct[:ticks]
    trace = None
    if keep_trace:
        trace = Trace(np.array(times), np.array(positions), np.array(p_true), correct.copy())
    return EpisodeResult(
        success=closed and world.at_grasp(goal),
        time_s=ticks * dt,
        frac_correct=float(correct.mean()) if ticks else 0.0,
        settled_at=settled_fraction(correct),
        ticks=ticks,
        trace=trace,
    )


def record_demo(
    world: World,
    user: SimulatedUser,
    predictor: GoalPredictor | None = None,
    arbitration: Arbitration | None = None,
    max_time: float = 40.0,
) -> dict:
    """One episode of `user`, recorded as a demonstration: the columns and outcome of the
    wire's DEMO message (protocols/messages.py), as arrays, one row per tick.

    Without a predictor the user moves alone. With one (and an arbitration), the robot
    assists as in `run_episode`, and the demo keeps its posterior and alpha per tick: what
    the goal-learner's rejection rule judges."""
    world.reset()
    dt = world.control_dt
    n_goals = len(world.goal_set)
    if predictor is not None:
        predictor.reset()
    names = ("time", "position", "orientation", "user_twist", "command_twist", "posterior")
    rows: dict[str, list] = {k: [] for k in (*names, "alpha")}
    uniform = np.full(n_goals, 1.0 / n_goals)
    outcome = "ended"  # the time ran out
    for _ in range(round(max_time / dt)):
        hand = world.hand()
        command = user.act(world.time, hand.position, hand.orientation, hand.linear_velocity)
        if command.close:
            outcome = "closed"
            break
        twist, alpha, posterior = command.twist, 0.0, uniform
        if predictor is not None:
            posterior = predictor.update(
                hand.position, hand.orientation, command.linear, command.angular, dt
            ).copy()
            if arbitration is not None:
                alpha = arbitration.alpha(arbitration.confidence_of(posterior))
            if alpha > 0.0:
                grasp = closest_grasp(
                    predictor.goals, int(np.argmax(posterior)), hand.position, hand.orientation
                )
                prediction = straight_line_prediction(hand.position, hand.orientation, grasp)
                twist = blend(twist, prediction, alpha)
        for name, value in zip(
            names,
            (world.time, hand.position, hand.orientation, command.twist, twist, posterior),
            strict=True,
        ):
            rows[name].append(value)
        rows["alpha"].append(alpha)
        world.apply(twist, close_gripper=False)
    hand = world.hand()
    at_goal = grasped_goal(world.goal_set, hand.position, hand.orientation)
    demo = {k: np.asarray(v, dtype=float) for k, v in rows.items()}
    demo.update(
        outcome=outcome,
        at_goal=at_goal if outcome == "closed" else None,
        ticks=len(demo["alpha"]),
        dt=dt,
        arbitration="none" if arbitration is None else arbitration.name,
    )
    return demo
