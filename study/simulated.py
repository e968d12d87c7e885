"""Simulated participants through a study, over the services, so a lab can rehearse the whole
study before anyone comes in (`assist study analyze PROTOCOL --simulated N`).

Participant number k is a simulated user (sim/users.py) of the strategies in turn within
their between-subject group, their parameters drawn from (the protocol's seed, k); in a
training study a learning user (sim/learning_users.py, `_Person`). Each trial of their schedule
(study/design.py) is a session of its own on its scene: the runner starts it, reads the
scene, starts the trial's episode with its `trial` (the target, and the robot made wrong
where the cell says so, docs/protocol.md), and the user plays it on the simulated clock until
they close the gripper or the trial's time-out; the demo that comes back is the trial's
record. In a guess or probe phase the participant is a simulated observer (sim/observers.py,
sim/outside_observers.py: the families outside the learner's model first, then its own, in
turn), who answers each snippet from the messages alone (clients/guesser.py
`simulated_answer`: a probe watched to each checkpoint in turn, pressed at the first one
they are sure at). After a block, a simulated participant answers only the preference
question, by the
documented rule in `preference`: they prefer the mode in which the block's trials took them
less time. They leave the workload, trust and free-text items unanswered (no rule for them
would be more than made up).
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import zenoh

from clients.guesser import GuessingClient, run_simulated_guesser, simulated_answer
from clients.runner import SessionRunner
from learners.base.scene import Scene
from learners.legibility.observer import layout_of
from protocols.messages import DEMO, FEEDBACK, SessionOptions
from protocols.schema import ProtocolError
from sim.learning_users import STARTS, LearningUser, sample_learning_user
from sim.observers import KINDS as MODEL_KINDS
from sim.observers import draw_observers
from sim.outside_observers import FAMILIES, draw_outside
from sim.users import STRATEGIES, SimulatedUser, sample_user
from study.design import Block, Trial, between_groups, group_of, schedule
from study.protocol import Protocol
from study.records import StudyRecords
from study.trials import (
    guess_row,
    probe_row,
    probe_start,
    session_options,
    trial_message,
    trial_row,
)

DEMO_WAIT_S = 10.0
FEEDBACK_WAIT_S = 20.0  # the goal-learner's report follows the demo's storing
PREFERENCE_UNIT_S = 1.0  # the time difference that moves a preference one step on the scale
OBSERVER_KINDS = (*FAMILIES, *MODEL_KINDS)  # a watching participant's, in turn: outside first


def preference(times: dict[str, list[float]]) -> dict:
    """A simulated participant's answer after a block with two modes: the mode whose trials
    took less time on average (time-outs at their limit), and how strongly on a 1-3 scale:
    one step per PREFERENCE_UNIT_S of difference, at most 3. Equal times: no preference."""
    (a, ta), (b, tb) = sorted((m, float(np.mean(t))) for m, t in times.items())
    if ta == tb:
        return {"modes": [a, b], "preferred": None, "strength": 0}
    strength = int(min(3, max(1, np.ceil(abs(ta - tb) / PREFERENCE_UNIT_S))))
    return {"modes": [a, b], "preferred": a if ta < tb else b, "strength": strength}


class _Episode:
    """One trial's session: started, its scene read, the trial's episode begun; its demo
    and, where a goal-learner runs, its feedback report as they come."""

    def __init__(self, zsession: zenoh.Session, user: str, options: SessionOptions):
        self.demo: dict | None = None
        self.report: dict | None = None
        self._ready, self._reported = threading.Event(), threading.Event()
        topics = {"demo": self._on_demo, "feedback": self._on_feedback}
        self.runner = SessionRunner(zsession, user, options, topics)
        self.scene = Scene.from_dict(self.runner.client.started["scene"])

    def _on_demo(self, payload: bytes) -> None:
        demo = DEMO.parse(payload)
        if demo["episode"] == self.runner.episode:
            self.demo = demo
            self._ready.set()

    def _on_feedback(self, payload: bytes) -> None:
        report = FEEDBACK.parse(payload)
        if report["episode"] == self.runner.episode:
            self.report = report
            self._reported.set()

    def wait_demo(self) -> dict:
        if not self._ready.wait(DEMO_WAIT_S):
            raise ProtocolError("unavailable", "no demo came for the trial")
        return self.demo

    def wait_report(self) -> dict:
        if not self._reported.wait(FEEDBACK_WAIT_S):
            raise ProtocolError("unavailable", "no feedback came for the trial")
        return self.report


def watches(protocol: Protocol) -> bool:
    """A study with guess or probe phases: its simulated participants are observers too."""
    return any(phase.task != "teleop" for phase in protocol.phases)


def drives(protocol: Protocol) -> bool:
    return any(phase.task == "teleop" for phase in protocol.phases)


def learns(protocol: Protocol) -> bool:
    """A training study (feedback is one of its factors): its simulated participants are
    learning users (sim/learning_users.py), and a goal-learner reports on every trial."""
    return "feedback" in protocol.factors


class _Person:
    """A simulated participant across their trials: a simulated user of a strategy, or in a
    training study a learning user (habit `axis` or `detour` in turn, adaptability uniform
    on [0.25, 1], as `assist bench training` draws them), who learns after every trial from
    its outcome and, where the trial's feedback is on, from the robot's report."""

    def __init__(self, protocol: Protocol, number: int, kind: str):
        rng = np.random.default_rng([protocol.seed, number])
        self.learning: LearningUser | None = None
        self.observer = None
        user, _, observer = kind.partition("/") if drives(protocol) else ("", "", kind)
        if observer:  # their own draw of their kind's parameters, by number
            draw = draw_observers if observer in MODEL_KINDS else draw_outside
            self.observer = draw(number + 1, protocol.seed, observer)[number]
        if not user:
            return
        if learns(protocol):
            start = user.removeprefix("learning-")
            self.learning = sample_learning_user(start, float(rng.uniform(0.25, 1.0)), rng)
        else:
            self.params = sample_user(user, rng)

    @staticmethod
    def kind(protocol: Protocol, number: int) -> str:
        """Participant `number`'s kind, in turn within their between-subject group (the
        groups alternate by number too: by the number alone, every participant of one
        group would be of one kind)."""
        turn = number // len(between_groups(protocol))
        kinds = []
        if drives(protocol):
            if learns(protocol):
                kinds.append(f"learning-{STARTS[turn % len(STARTS)]}")
            else:
                kinds.append(STRATEGIES[turn % len(STRATEGIES)])
        if watches(protocol):
            kinds.append(OBSERVER_KINDS[turn % len(OBSERVER_KINDS)])
        return "/".join(kinds)

    def user(self, scene: Scene, target: int, noise_seed: int, dt: float):
        if self.learning is not None:
            return self.learning.episode(scene, target, noise_seed, dt)
        return SimulatedUser(self.params, scene, target, np.random.default_rng(noise_seed), dt)

    def after(self, row: dict, scene: Scene, report: dict | None) -> None:
        """What they take from a trial: its time for its distance, and the report shown."""
        if self.learning is None:
            return
        grasps = [g.position for g in scene.objects[row["target"]].grasps]
        distance = min(float(np.linalg.norm(g - scene.start_position)) for g in grasps)
        self.learning.learn(row["time_s"], distance, report)


def enrol_simulated(records: StudyRecords, protocol: Protocol, participants: int) -> list:
    """Enrol `participants` simulated participants, in turn; (id, number, kind) each."""
    enrolled = []
    for _ in range(participants):
        number = records.next_number(protocol.name)
        kind = _Person.kind(protocol, number)
        pid, number = records.enrol(protocol.name, kind, group_of(protocol, number))
        enrolled.append((pid, number, kind))
    return enrolled


def run_participant(
    zsession: zenoh.Session,
    protocol: Protocol,
    records: StudyRecords,
    enrolled: tuple[str, int, str],
    on_trial: Callable[[], None] = lambda: None,
) -> str:
    """Run an enrolled simulated participant's whole schedule; their id."""
    pid, number, kind = enrolled
    person = _Person(protocol, number, kind)
    place = 0
    for block in schedule(protocol, number):
        times: dict[str, list[float]] = {}
        for trial in block.trials:
            if trial.task != "teleop":
                rng = np.random.default_rng([protocol.seed, number, place])
                records.add_trial(_watched(zsession, pid, place, trial, person.observer, rng))
                place += 1
                on_trial()
                continue
            row, scene, report = _trial(zsession, protocol, pid, place, trial, person, number)
            records.add_trial(row)
            if row["outcome"] != "no_input":
                shown = report if trial.conditions["feedback"] == "on" else None
                person.after(row, scene, shown)
            if not trial.practice:
                times.setdefault(trial.conditions["mode"], []).append(row["time_s"])
            place += 1
            on_trial()
        _answer(records, pid, block, times)
    return pid


def _answer(records: StudyRecords, pid: str, block: Block, times: dict) -> None:
    if "preference" in block.questionnaire and len(times) == 2:
        records.add_answer(pid, block, "preference", preference(times))


def _trial(zsession, protocol: Protocol, pid: str, place: int, trial: Trial, person, number):
    """One trial through the services: its record, its scene, and its feedback report (None
    where no goal-learner reports: outside a training study)."""
    c = trial.conditions
    episode = _Episode(zsession, pid, session_options(trial, f"t{place}", clock="sim"))
    runner = episode.runner
    try:
        message, target, wrong = trial_message(protocol, trial, len(episode.scene.objects))
        runner.next_episode(c["mode"], message)
        noise_seed = int(np.random.default_rng([protocol.seed, number, place]).integers(2**31))
        user = person.user(episode.scene, target, noise_seed, runner.dt)
        played = runner.play(user, round(trial.timeout_s / runner.dt))
        # closed, the demo comes at once, and the report on it (one closed at a goal) before
        # the session ends; timed out, the demo comes with the session's end
        demo = episode.wait_demo() if played.inputs and played.closed else None
        reported = demo is not None and demo["at_goal"] is not None and learns(protocol)
        report = episode.wait_report() if reported else None
    finally:
        runner.end()
    if played.inputs and not played.closed:
        demo = episode.wait_demo()
    session = runner.client.session
    scene = runner.client.started["scene"]
    row = trial_row(pid, place, trial, session, target, wrong, demo, scene)
    row["tc"] = None if report is None else report["reference"]["settled_at"]
    return row, episode.scene, report


def _watched(zsession, pid: str, place: int, trial: Trial, observer, rng) -> dict:
    """A guess or probe trial through the legibility service, answered by the observer."""
    client = GuessingClient(zsession, pid, f"t{place}")
    if trial.task == "probe":
        fields, target = probe_start(trial)
        started = client.start(**fields, play=False)
        layout = layout_of(Scene.from_dict(started["scene"]))
        goal, not_sure, pressed_at = simulated_answer(observer, layout, started["snippet"], rng)
        client.guess(0, goal=goal, not_sure=not_sure, pressed_at=pressed_at)
        answer = {"goal": goal, "not_sure": not_sure, "pressed_at": pressed_at}
        return probe_row(pid, place, trial, client.session, target, answer, started)
    run = run_simulated_guesser(client, observer, trial.seed, trial.queries, rng)
    return guess_row(pid, place, trial, client.session, run["last"])


def run_simulated(
    zsession: zenoh.Session,
    protocol: Protocol,
    records: StudyRecords,
    participants: int,
    concurrency: int = 6,
    on_trial: Callable[[], None] = lambda: None,
) -> list[str]:
    """`participants` simulated participants enrolled, then run, up to `concurrency` at
    once; their ids."""
    enrolled = enrol_simulated(records, protocol, participants)
    with ThreadPoolExecutor(concurrency, thread_name_prefix="participant") as pool:
        futures = [
            pool.submit(run_participant, zsession, protocol, records, e, on_trial) for e in enrolled
        ]
        return [f.result() for f in futures]
