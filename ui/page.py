"""One browser page of `assist ui`: a Zenoh client of docs/protocol.md like any other.

A participant's page is bound to one user by its hello; every key it reaches is built here
from that user (protocols/keys.py), so no message of the page can name another user's
session. Its messages are the wire's own, checked with the wire's schemas before anything is
sent, and the services check them again: a page learns what was wrong exactly as a Python
client would. No learning or assistance happens here.
"""

from __future__ import annotations

import json
import logging
import secrets
import threading
from collections.abc import Callable
from pathlib import Path

import zenoh

from clients.session import SessionClient
from protocols import keys
from protocols.messages import (
    EPISODE_START,
    FEEDBACK_HISTORY,
    GUESS,
    GUESS_REPLY,
    GUESSING_START,
    GUESSING_STARTED,
    INPUT,
    SESSION_END,
    SESSION_START,
    SessionOptions,
)
from protocols.schema import ProtocolError, loads
from protocols.ui import (
    DEFAULT_CAMERA,
    HELLO,
    PAGE_MESSAGES,
    STUDY_ANSWER,
    STUDY_CONSENT,
    STUDY_MESSAGES,
    checked,
)
from services.bus import query

log = logging.getLogger("assist.ui")

Emit = Callable[[str, str], None]  # (topic, the event's body as JSON text), from any thread
RELAYED = ("state", "belief", "error", "feedback")  # relayed as they come
GUESS_TIMEOUT_S = 60.0  # a new scene's snippet pool takes ~20 s to build


def error_body(error: ProtocolError, key: str = "") -> dict:
    """An `assist.error/1` body for the page, as a service would send it."""
    return {"service": "ui", "code": error.code, "message": error.message, "key": key}


def demo_summary(payload: bytes) -> str:
    """What a page shows of a demo (the whole one is ~300 KB of columns): how it ended."""
    demo = loads(payload)
    fields = ("demo_id", "episode", "outcome", "at_goal", "ticks", "goals", "arbitration")
    return json.dumps({k: demo.get(k) for k in fields})


class Page:
    """The page's side of the server: hello, then requests, each answered or refused."""

    def __init__(
        self,
        zsession: zenoh.Session,
        emit: Emit,
        assignments: dict[str, dict],
        study=None,
        logins: Path | None = None,
    ):
        self.zenoh = zsession
        self.emit = emit
        self.assignments = assignments  # user -> what the experimenter set up for them
        self.study_host = study  # the study the server runs (ui/study_page.py), if any
        self.logins = logins  # the secure profile's users file: a page logs in by it
        self.study = None  # this page's participant's run of it
        self.role: str | None = None
        self.user: str | None = None
        self.drive: SessionClient | None = None
        self.guessing: str | None = None  # the running guessing session's name
        self.camera = dict(DEFAULT_CAMERA)
        self._lock = threading.Lock()  # one request at a time touches the sessions

    # --- hello ---------------------------------------------------------------------------

    def hello(self, message: dict) -> dict:
        """Bind the page to its role (and a participant's page to its user): once."""
        if self.role is not None:
            raise ProtocolError("wrong_schema", "hello was sent already; a page's user is fixed")
        hello = HELLO.validate(message)
        if hello["role"] == "participant":
            if not hello.get("user"):
                raise ProtocolError("wrong_schema", "a participant's hello names its user")
            self.user = keys.check_name("user", hello["user"])
        if self.logins is not None:
            self._log_in(hello)
        self.role = hello["role"]
        assignment = self.assignments.get(self.user) if self.user else None
        if assignment and "camera" in assignment:
            self.camera = assignment["camera"]
        welcome = {"role": self.role, "user": self.user, "assignment": assignment}
        if self.study_host is not None and self.user:
            self.study = self.study_host.run_of(self.user, self.emit)
            if self.study is not None:
                welcome["study"] = self.study.status()
        return welcome

    def _log_in(self, hello: dict) -> None:
        """Under the secure profile a page is its user's only with their password (the
        experimenter's page, the experimenter's); refused alike for a wrong name or password."""
        from services.access import EXPERIMENTER_USER, check_login

        name = self.user if hello["role"] == "participant" else EXPERIMENTER_USER
        if not check_login(self.logins, name, hello.get("password") or ""):
            self.user = None
            raise ProtocolError("unknown_user", "log in: a wrong name or password")

    # --- requests ------------------------------------------------------------------------

    def handle(self, body) -> dict | None:
        """One wire message from the page: the reply's body, or None (an input). Raises
        ProtocolError for what is refused."""
        if self.role != "participant":
            raise ProtocolError("wrong_schema", "send hello as a participant first")
        if self.study is not None:
            return self._study_request(body)
        schema, message = checked(body, PAGE_MESSAGES, "a page")
        if schema is INPUT:
            return self._input(message)
        with self._lock:
            if schema is SESSION_START:
                return self._start(message)
            if schema is EPISODE_START:
                return self._running().next_episode(message.get("arbitration"))
            if schema is SESSION_END:
                reply = self._running().end()
                self._close_drive()
                return reply
            if schema is GUESSING_START:
                return self._start_guessing(message)
            return self._guess(message)

    def _study_request(self, body) -> dict | None:
        """A study participant's page: their inputs, and the study's own requests; it starts
        no session of its own (each trial's is the study's)."""
        allowed = {**STUDY_MESSAGES, INPUT.id: INPUT, GUESS.id: GUESS}
        schema, message = checked(body, allowed, "a study's page")
        if schema is INPUT:
            self.study.send({k: v for k, v in _fields(message).items() if k != "seq"})
            return None
        if schema is GUESS:  # an answer in a guess or probe trial, from the page's view
            return self.study.guess(_fields(message), self.camera)
        with self._lock:
            if schema is STUDY_CONSENT:
                return self.study.consent()
            if schema is STUDY_ANSWER:
                return self.study.answer(message["instrument"], message["answer"])
            relays = {topic: self._relay(topic) for topic in RELAYED}
            relays["demo"] = lambda payload: self.emit("demo", demo_summary(payload))
            return self.study.start_trial(self.camera, relays)

    def _running(self) -> SessionClient:
        if self.drive is None:
            raise ProtocolError("unknown_session", "no session is running on this page")
        return self.drive

    def _input(self, message: dict) -> None:
        client = self._running()
        # the server numbers the page's inputs (its queries wait for them, docs/protocol.md)
        client.send_message({k: v for k, v in _fields(message).items() if k != "seq"})

    def _start(self, message: dict) -> dict:
        self._close_drive()
        fields = _fields(message)
        fields["session"] = fields.get("session") or f"ui-{secrets.token_hex(3)}"
        fields["camera"] = self.camera  # the page's view, kept with the session and its demos
        if fields.get("clock", "real") != "real":
            raise ProtocolError("out_of_range", "a page drives on the real clock")
        relay = {topic: self._relay(topic) for topic in RELAYED}
        relay["demo"] = lambda payload: self.emit("demo", demo_summary(payload))
        self.drive = SessionClient.start(self.zenoh, self.user, SessionOptions(**fields), relay)
        log.info("page started session user=%r session=%r", self.user, self.drive.session)
        return {**self.drive.started, "camera": self.camera, "trend": self._trend()}

    def _trend(self) -> list[float]:
        """The user's t_c (reference.settled_at) episode by episode so far, for the feedback's
        trend chart: empty for a new user, or where the goal-learner does not answer."""
        try:
            key = keys.feedback_key(self.user, "history")
            history = query(self.zenoh, key, b"", FEEDBACK_HISTORY, timeout=2.0)
        except ProtocolError:
            return []
        return [report["reference"]["settled_at"] for report in history["reports"]]

    def _relay(self, topic: str):
        return lambda payload: self.emit(topic, payload.decode("utf-8", "replace"))

    def _start_guessing(self, message: dict) -> dict:
        name = f"ui-guess-{secrets.token_hex(3)}"
        body = GUESSING_START.dump(**{**_fields(message), "play": False})  # the page plays
        key = keys.session_key(self.user, name, "guessing")
        reply = query(self.zenoh, key, body, GUESSING_STARTED, timeout=GUESS_TIMEOUT_S)
        self.guessing = name
        return {**reply, "camera": self.camera}

    def _guess(self, message: dict) -> dict:
        if self.guessing is None:
            raise ProtocolError("unknown_session", "no guessing session is running on this page")
        key = keys.session_key(self.user, self.guessing, "guess")
        body = GUESS.dump(**{**_fields(message), "camera": self.camera})  # the page's view
        reply = query(self.zenoh, key, body, GUESS_REPLY)
        if reply["done"]:
            self.guessing = None
        return reply

    # --- the end -------------------------------------------------------------------------

    def _close_drive(self) -> None:
        if self.drive is not None:
            self.drive.close()  # its lease withdrawn: the assist service ends the session
            self.drive = None

    def close(self) -> None:
        with self._lock:
            self._close_drive()
            if self.study is not None:
                self.study.close(self.emit)


def _fields(message: dict) -> dict:
    """A checked message's fields as a sender gives them: optional ones left out stay out."""
    return {k: v for k, v in message.items() if k != "schema" and v is not None}
