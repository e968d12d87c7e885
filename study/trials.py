"""A trial on the wire and in the records, alike for a person's page and a simulated
participant: the `trial` its episode starts with (docs/protocol.md, *Trials*), and the
record made from the demo that comes back."""

from __future__ import annotations

import numpy as np

from learners.assist.effort import demo_effort
from learners.base.scene import Scene
from protocols.messages import SessionOptions
from study.design import Trial
from study.protocol import Protocol

EFFORT_COLUMNS = (  # the demo's columns effort reads, as arrays
    "user_twist",
    "command_twist",
    "alpha",
    "robot_twist",
    "position",
    "orientation",
    "tick_dt",
)


def session_options(trial: Trial, session: str, **more) -> SessionOptions:
    """The session a trial runs in: its scene, mode and P (`more`: the clock, the camera)."""
    c = trial.conditions
    return SessionOptions(
        session=session,
        seed=trial.seed,
        difficulty=c["difficulty"],
        arbitration=c["mode"],
        policy=c["policy"],
        **more,
    )


def trial_message(protocol: Protocol, trial: Trial, goals: int) -> tuple[dict, int, int | None]:
    """The episode's `trial` for a scene of `goals` goals, its target and the robot's wrong
    goal (None: the prediction is left alone)."""
    target = trial.target(goals)
    message: dict = {"target": target}
    wrong = None
    if trial.conditions["correctness"] == "wrong":
        wrong = trial.wrong_goal(goals)
        message["wrong"] = {
            "goal": wrong,
            "until": protocol.wrong.until,
            "bias": protocol.wrong.bias,
        }
    return message, target, wrong


def trial_row(
    participant: str,
    place: int,
    trial: Trial,
    session: str,
    target: int,
    wrong: int | None,
    demo: dict | None,
    scene: dict,
) -> dict:
    """The records' row of a trial (study/records.py) from its demo (None: it was closed
    before any input, and no demo came) in its `scene` (the wire's)."""
    base = {**_row(participant, place, trial, session), "target": target, "wrong_goal": wrong}
    if demo is None:
        return {**base, **NO_DEMO, "outcome": "no_input"}
    arrays = {k: np.asarray(demo[k], dtype=float) for k in EFFORT_COLUMNS if demo.get(k)}
    posterior = np.asarray(demo["posterior"], dtype=float)
    tick_dt = demo.get("tick_dt")  # measured on the real clock
    return {
        **base,
        "demo_id": demo["demo_id"],
        "outcome": demo["outcome"],
        "at_goal": demo["at_goal"],
        "success": demo["outcome"] == "closed" and demo["at_goal"] == target,
        "time_s": float(np.sum(tick_dt)) if tick_dt else demo["ticks"] * demo["dt"],
        "ticks": demo["ticks"],
        "p_target": posterior[:, target].round(4).tolist(),
        "predicted": posterior.argmax(axis=1).tolist(),
        "input_integral": demo_effort({**demo, **arrays}, Scene.from_dict(scene).goal_set())[
            "input_integral"
        ],
    }


def probe_start(trial: Trial) -> tuple[dict, int]:
    """A probe trial's `assist.guessing.start` fields and its target. The target is chosen
    before the session starts, from the legibility scene of the trial's seed (fixed
    geometry, sim/scenes.py: the service draws the same scene from the seed)."""
    from sim.scenes import make_scene

    target = trial.target(len(make_scene(trial.seed, "legibility").objects))
    probe = {"motion": trial.conditions["motion"], "goal": target}
    return {"seed": trial.seed, "probe": probe}, target


def guess_start(trial: Trial) -> dict:
    """A guess trial's `assist.guessing.start` fields: the learner's active queries."""
    return {"seed": trial.seed, "queries": trial.queries, "mode": "active"}


def guess_row(participant: str, place: int, trial: Trial, session: str, reply: dict) -> dict:
    """The records' row of a guess trial: how many snippets were answered, and the observer
    model version the last answer made (each answer is in the service's store)."""
    return {
        **_watched(participant, place, trial, session),
        "outcome": "answered",
        "answers": reply["answered"],
        "observer_version": reply.get("model_version"),
    }


def probe_row(
    participant: str,
    place: int,
    trial: Trial,
    session: str,
    target: int,
    answer: dict,
    started: dict,
) -> dict:
    """The records' row of a probe trial: its target, the answer (`at_goal`, None for not
    sure), when it was pressed (`time_s`) of the motion's `duration_s`, and the observer
    model version its motion was made for."""
    goal = None if answer.get("not_sure") else answer["goal"]
    return {
        **_watched(participant, place, trial, session),
        "target": target,
        "outcome": "not_sure" if goal is None else "answered",
        "at_goal": goal,
        "success": goal == target,
        "time_s": float(answer["pressed_at"]),
        "answers": 1,
        "duration_s": float(started["snippet"]["stop_s"]),
        "observer_version": started.get("model_version"),
    }


def _watched(participant: str, place: int, trial: Trial, session: str) -> dict:
    return {
        **_row(participant, place, trial, session),
        **NO_DEMO,
        "target": None,
        "wrong_goal": None,
    }


# a row's columns that come from a demo, for a trial that has none
NO_DEMO = {
    "demo_id": None,
    "at_goal": None,
    "success": False,
    "time_s": 0.0,
    "ticks": 0,
    "p_target": [],
    "predicted": [],
    "input_integral": 0.0,
}


def _row(participant: str, place: int, trial: Trial, session: str) -> dict:
    """What every trial's row says of it: whose, where in the schedule, its conditions."""
    return {
        "participant": participant,
        "phase": trial.phase,
        "block": trial.block,
        "place": place,
        "practice": trial.practice,
        "seed": trial.seed,
        "conditions": trial.conditions,
        "session": session,
        "tc": None,
        "task": trial.task,
    }
