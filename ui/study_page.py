"""A participant's study on their page (`assist study run`, docs/study.md): the consent screen,
each trial of their schedule as a session of its own (its target told on the page where the
protocol says so, and sent to the services as the episode's `trial`), the questionnaires
after each block, and the records of it all. The page is a thin view of `status()`; every
step is decided here, from the records, so a page reopened (or the runner restarted) goes
on where the participant was.

A teleoperation trial ends when the participant closes the gripper, or at its time-out, when
the session is ended for them; its demo is the trial's record (study/trials.py). A guess or
probe trial is a guessing session of the legibility service, its snippets played on the page;
it ends with its last answer (it has no time-out: a person watching is not kept waiting on).
"""

from __future__ import annotations

import json
import logging
import secrets
import threading
from collections.abc import Callable

import zenoh

from clients.session import SessionClient
from protocols import keys
from protocols.messages import (
    DEMO,
    GUESS,
    GUESS_REPLY,
    GUESSING_START,
    GUESSING_STARTED,
    GUESSING_STOP,
    GUESSING_STOPPED,
)
from protocols.schema import ProtocolError
from services.bus import query
from study.design import Block, group_of, schedule
from study.protocol import Protocol
from study.questionnaires import checked_answer, items
from study.records import StudyRecords
from study.trials import (
    guess_row,
    guess_start,
    probe_row,
    probe_start,
    session_options,
    trial_message,
    trial_row,
)

log = logging.getLogger("assist.ui")
NO_DEMO_WAIT_S = 10.0  # after a time-out's end, a trial with no demo had no input
GUESS_START_S = 60.0  # a new scene's snippet pool takes ~20 s to build
BELIEF_SHOWN = {"sparse": "sparse", "full": "bars", "hidden": "none"}  # the page's names


class StudyHost:
    """The study the server runs: its protocol and records; a participant's run by id."""

    def __init__(self, zsession: zenoh.Session, protocol: Protocol, records: StudyRecords):
        self.zenoh, self.protocol, self.records = zsession, protocol, records
        self._lock = threading.Lock()
        # one run per participant, whichever of their pages has it: two tabs of one
        # participant share their place in the schedule, never run two trials at once
        self._runs: dict[str, ParticipantRun] = {}

    def enrol(self) -> tuple[str, int]:
        """A new participant (a person) of the study: their pseudonymous id and number."""
        with self._lock:
            number = self.records.next_number(self.protocol.name)
            return self.records.enrol(
                self.protocol.name, "person", group_of(self.protocol, number), consented=False
            )

    def run_of(self, participant: str, emit: Callable[[str, str], None]) -> ParticipantRun | None:
        """The participant's run, now shown on the page of `emit` too (None: not in this
        study)."""
        with self._lock:
            run = self._runs.get(participant)
            if run is None:
                found = self.records.participant(participant)
                if found is None or found["protocol"] != self.protocol.name:
                    return None
                run = self._runs[participant] = ParticipantRun(self, found)
            run.pages.append(emit)
            return run


class ParticipantRun:
    """Where a participant is in their schedule, and the trial running on their page."""

    def __init__(self, host: StudyHost, participant: dict):
        self.host = host
        self.pages: list[Callable[[str, str], None]] = []  # the emits of their open pages
        self.pid, self.number = participant["id"], participant["number"]
        self.consented = participant["consented_at"] is not None
        self.blocks = schedule(host.protocol, self.number)
        self.trials = [(b, t) for b in self.blocks for t in b.trials]
        self.client: SessionClient | None = None
        self.running: dict | None = None  # the trial on the page: place, target, scene, ...
        self._timer: threading.Timer | None = None
        self._lock = threading.Lock()

    # --- where they are ------------------------------------------------------------------

    def _place(self) -> int:
        return len(self.host.records.trials(self.pid))

    def _pending_block(self) -> Block | None:
        """The block just finished whose questionnaire is not answered yet."""
        place = self._place()
        if place == 0:
            return None
        block, _ = self.trials[place - 1]
        finished = place == len(self.trials) or self.trials[place][0] is not block
        if not finished or not block.questionnaire:
            return None
        answered = {
            a["instrument"]
            for a in self.host.records.answers(self.pid)
            if (a["phase"], a["block"]) == (block.phase, block.index)
        }
        return block if set(block.questionnaire) - answered else None

    def status(self) -> dict:
        """What the page shows now (the `study` event's body)."""
        protocol = self.host.protocol
        out = {"participant": self.pid, "title": protocol.title, "total": len(self.trials)}
        place = self._place()
        if not self.consented:
            return {**out, "step": "consent", "consent": protocol.consent.strip()}
        block = self._pending_block()
        if block is not None:
            answered = {
                a["instrument"]
                for a in self.host.records.answers(self.pid)
                if (a["phase"], a["block"]) == (block.phase, block.index)
            }
            modes = self._modes(block)
            asked = [
                {"instrument": i, "items": items(i, modes)}
                for i in block.questionnaire
                if i not in answered
            ]
            return {**out, "step": "questionnaire", "questions": asked, "break_s": block.break_s}
        if self.running is not None:
            return {**out, "step": "running", "place": self.running["place"]}
        if place == len(self.trials):
            return {**out, "step": "done"}
        _, trial = self.trials[place]
        return {
            **out,
            "step": "trial",
            "place": place,
            "practice": trial.practice,
            "phase": trial.phase,
            "task": trial.task,
            "target_told": trial.target_told,
        }

    def _modes(self, block: Block) -> list[str]:
        """The block's modes in the order the participant met them."""
        seen: list[str] = []
        for trial in block.trials:
            if not trial.practice and trial.conditions["mode"] not in seen:
                seen.append(trial.conditions["mode"])
        return seen

    # --- the page's requests -------------------------------------------------------------

    def consent(self) -> dict:
        if not self.consented:
            self.host.records.consent(self.pid)
            self.consented = True
            log.info("study participant=%s consented", self.pid)
        return self.status()

    def start_trial(self, camera: dict, relays: dict) -> dict:
        """The next trial's session on the page: its start reply, the trial, the target."""
        with self._lock:
            step = self.status()
            if step["step"] != "trial":
                raise ProtocolError("out_of_range", f"the study is at its {step['step']} step")
            place = step["place"]
            trial = self.trials[place][1]
            if trial.task != "teleop":
                return self._start_watching(place, trial, camera)
            c = trial.conditions
            options = session_options(trial, f"{self.pid}-t{place}", camera=camera)
            topics = {k: v for k, v in relays.items() if k != "feedback" or c["feedback"] == "on"}
            shown = relays["demo"]
            topics["demo"] = lambda payload: (shown(payload), self._on_demo(payload))
            client = SessionClient.start(self.host.zenoh, self.pid, options, topics)
            scene = client.started["scene"]
            message, target, wrong = trial_message(self.host.protocol, trial, len(scene["objects"]))
            try:
                episode = client.next_episode(trial=message)
            except BaseException:
                client.close()
                raise
            self.client = client
            self.running = {
                "place": place,
                "trial": trial,
                "target": target,
                "wrong": wrong,
                "scene": scene,
                "episode": episode["episode"],
                "inputs": 0,
            }
            self._timer = threading.Timer(trial.timeout_s, self._time_out, args=(place,))
            self._timer.daemon = True
            self._timer.start()
            log.info("study participant=%s trial=%d started", self.pid, place)
            return {
                **client.started,
                "state": episode["state"],
                "episode": episode["episode"],
                "camera": camera,
                "trial": self._shown(
                    place,
                    trial,
                    target=target if trial.target_told else None,
                    belief=BELIEF_SHOWN[c["belief"]],
                    feedback=c["feedback"] == "on",
                    timeout_s=trial.timeout_s,
                ),
            }

    def _shown(self, place: int, trial, **more) -> dict:
        """What the page is told of a trial it starts."""
        return {
            "place": place,
            "total": len(self.trials),
            "practice": trial.practice,
            "task": trial.task,
            **more,
        }

    def _start_watching(self, place: int, trial, camera: dict) -> dict:
        """A guess or probe trial: its guessing session (named afresh, so a trial run again
        after its page went is a session of its own), its first snippet for the page."""
        if trial.task == "probe":
            fields, target = probe_start(trial)
        else:
            fields, target = guess_start(trial), None
        name = f"t{place}-{secrets.token_hex(3)}"
        started = query(
            self.host.zenoh,
            keys.session_key(self.pid, name, "guessing"),
            GUESSING_START.dump(**fields, play=False),  # the page plays the motions
            GUESSING_STARTED,
            timeout=GUESS_START_S,
        )
        self.running = {"place": place, "trial": trial, "target": target, "name": name}
        self.running["started"] = started
        log.info("study participant=%s trial=%d started (%s)", self.pid, place, trial.task)
        return {
            "scene": started["scene"],
            "snippet": started["snippet"],
            "queries": started["queries"],
            "camera": camera,
            "trial": self._shown(place, trial, target=None),  # the goal is the answer asked for
        }

    def guess(self, fields: dict, camera: dict) -> dict:
        """An answer to the running guess or probe trial's snippet, passed to the legibility
        service; the last one records the trial."""
        with self._lock:
            running = self.running
            if running is None or "name" not in running:
                raise ProtocolError("unknown_session", "no guess or probe trial is running")
            key = keys.session_key(self.pid, running["name"], "guess")
            reply = query(self.host.zenoh, key, GUESS.dump(**fields, camera=camera), GUESS_REPLY)
            if not reply["done"]:
                return reply
            trial, place = running["trial"], running["place"]
            if trial.task == "probe":
                target, started = running["target"], running["started"]
                row = probe_row(self.pid, place, trial, running["name"], target, fields, started)
            else:
                row = guess_row(self.pid, place, trial, running["name"], reply)
            self.host.records.add_trial(row)
            self.running = None
            log.info("study participant=%s trial=%d recorded", self.pid, place)
        status = json.dumps(self.status())
        for emit in list(self.pages):
            emit("study", status)
        return reply

    def send(self, fields: dict) -> None:
        """One input of the page's running trial. A close before any input gets no demo
        from the services: the trial is recorded as having had none, at once."""
        client, running = self.client, self.running
        if client is None or running is None:
            raise ProtocolError("unknown_session", "no trial is running on this page")
        client.send_message(fields)
        if fields.get("close") and not running["inputs"]:
            threading.Thread(target=self._finish, args=(running, None), daemon=True).start()
        running["inputs"] += not fields.get("close")

    def answer(self, instrument: str, answer) -> dict:
        with self._lock:
            block = self._pending_block()
            if block is None or instrument not in block.questionnaire:
                raise ProtocolError("out_of_range", f"no {instrument!r} question is asked now")
            try:
                kept = checked_answer(instrument, answer, self._modes(block))
            except ValueError as exc:
                raise ProtocolError("out_of_range", f"{instrument}: {exc}") from None
            self.host.records.add_answer(self.pid, block, instrument, kept)
            return self.status()

    # --- the trial's end -----------------------------------------------------------------

    def _on_demo(self, payload: bytes) -> None:  # a Zenoh thread
        demo = DEMO.parse(payload)
        running = self.running
        if running is None or demo["episode"] != running["episode"]:
            return
        threading.Thread(target=self._finish, args=(running, demo), daemon=True).start()

    def _time_out(self, place: int) -> None:
        """The trial's time is up: its session is ended, so its demo comes and finishes it;
        one with no input has no demo, and is recorded as such."""
        running, client = self.running, self.client
        if running is None or running["place"] != place or client is None:
            return
        log.info("study participant=%s trial=%d timed out", self.pid, place)
        try:
            client.end()
        except Exception as error:  # refused, or the session went meanwhile: said, not raised
            log.warning("study participant=%s trial end: %s", self.pid, error)
        timer = threading.Timer(NO_DEMO_WAIT_S, self._finish, args=(running, None))
        timer.daemon = True
        timer.start()

    def _finish(self, running: dict, demo: dict | None) -> None:
        with self._lock:
            if self.running is not running:  # the page went, or it was recorded already
                return
            row = trial_row(
                self.pid,
                running["place"],
                running["trial"],
                self.client.session,
                running["target"],
                running["wrong"],
                demo,
                running["scene"],
            )
            self.host.records.add_trial(row)
            self.running = None
            if self._timer is not None:
                self._timer.cancel()
            self._close_client()
            log.info("study participant=%s trial=%d recorded", self.pid, running["place"])
        status = json.dumps(self.status())
        for emit in list(self.pages):
            emit("study", status)

    def _stop_guessing(self, name: str) -> None:
        """A watching trial left: its guessing session ended (off this thread), not left to
        idle out and count against the participant's quota."""
        key = keys.session_key(self.pid, name, "stop")

        def stop() -> None:
            try:
                query(self.host.zenoh, key, GUESSING_STOP.dump(), GUESSING_STOPPED)
            except ProtocolError as error:  # answered already, or the service went
                log.info("study participant=%s stop %s: %s", self.pid, name, error.code)

        threading.Thread(target=stop, name="stop-guessing", daemon=True).start()

    def _close_client(self) -> None:
        if self.client is not None:
            self.client.close()
            self.client = None

    def close(self, emit: Callable[[str, str], None]) -> None:
        """The page of `emit` went: once the participant has no page open, a running trial
        is left unrecorded, to be run again (a late timer or demo of it changes nothing)."""
        with self._lock:
            if emit in self.pages:
                self.pages.remove(emit)
            if self.pages:
                return  # another page of the participant still shows it
            if self._timer is not None:
                self._timer.cancel()
            if self.running is not None and "name" in self.running:  # a watching trial's
                self._stop_guessing(self.running["name"])
            self.running = None
            self._close_client()
