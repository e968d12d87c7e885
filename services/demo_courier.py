"""How the assist service's demos reach the goal-learner, whatever dies on the way: each
episode's rows are journalled in the outbox (services/outbox.py) as it runs, a finished
episode's demo goes into the outbox, is published on `demo` for the session's user, and a
delivery thread sends the outbox's demos, oldest first, on `@learner/<user>/<session>/demo`
until each is acknowledged. The episodes a dead service left running are sent as demos
marked `cut_short` by the next one.

The outbox's writes run on one demo thread of their own, so an input never waits for SQLite
or for a long episode's encoding.
"""

from __future__ import annotations

import logging
import secrets
import threading
import time
from concurrent.futures import Future, ThreadPoolExecutor

import zenoh

from protocols import keys
from protocols.messages import DEMO, DEMO_ACK
from protocols.schema import ProtocolError, dumps
from services.assist_session import AssistSession
from services.bus import query
from services.node import ServiceNode, shown
from services.outbox import JOURNAL_TICKS, Outbox, journal_bytes

log = logging.getLogger("assist.assist")  # the assist service's lines, as they were
ACK_TIMEOUT_S = 30.0  # a goal-learner re-fitting a long history may take a while to store
RETRY_S = 1.0  # how often unacknowledged demos are sent again
RETRIED_CODES = ("unavailable", "internal")  # a learner refusing so may take it later


class DemoCourier:
    """The demos of the sessions of `node` (the assist service: its Zenoh session, counters
    and log limiter), in the outbox it opened (and closes, after `stop`). The service tells
    it of each episode (`begin_episode`, `tick_recorded`, `episode_over`), of the end of a
    session (`session_ended`) and of the goal-learners' liveliness (`on_learner_alive`);
    `episode_over` sets the session's `last_demo_acked` once the learner acknowledges the
    demo. `dt` is the control period the demos name."""

    def __init__(self, node: ServiceNode, outbox: Outbox, dt: float):
        self.node, self.outbox, self.dt = node, outbox, dt
        self._writer = ThreadPoolExecutor(1, thread_name_prefix="assist-demo")
        self._learners: set[str] = set()
        self._acks: dict[str, threading.Event] = {}  # demo id -> set when acknowledged
        self._stopping = threading.Event()
        self._wake = threading.Event()
        self._recover()
        self._delivery = threading.Thread(target=self._deliver_loop, name="assist-deliver")
        self._delivery.daemon = True
        self._delivery.start()

    @property
    def learner_alive(self) -> bool:
        """Whether a goal-learner's liveliness token is seen."""
        return bool(self._learners)

    # --- the service's episodes -------------------------------------------------------------

    def begin_episode(self, live: AssistSession) -> None:
        """A new episode (under live.lock or before the session is shared): its demo id, and
        the journal its rows go into until it ends."""
        live.demo_id, live.journalled = secrets.token_hex(12), 0
        header = self._header(live, "cut_short", None, 0)
        self._writer.submit(
            self._guarded_write, self.outbox.journal, live.demo_id, header, live.recording.widths
        )

    def tick_recorded(self, live: AssistSession) -> None:
        """A tick went into the recording (under live.lock): every JOURNAL_TICKS ticks, the
        rows since the last journal write go into the journal."""
        if live.recording.ticks - live.journalled >= JOURNAL_TICKS:
            self._journal_rows(live)

    def journal_the_rest(self, live: AssistSession) -> None:
        """The service is stopping (under live.lock): the running episode's rows not yet
        journalled, for the next service to send cut short."""
        if not live.over and live.recording.ticks > live.journalled:
            self._journal_rows(live)

    def episode_over(self, live: AssistSession, outcome: str, at_goal: int | None) -> Future | None:
        """The episode ended (under live.lock): its demo saved, published and delivered, if
        it has a tick (a demo of none has no trajectory); returns the saving under way."""
        recording = live.recording
        if recording.ticks == 0:
            self._writer.submit(self.outbox.drop_journal, live.demo_id)
            return None
        header = self._header(live, outcome, at_goal, recording.ticks)
        live.last_demo_acked = self._acks[live.demo_id] = threading.Event()
        self.node.count("demos")
        return self._writer.submit(self._save_demo, header, recording.message())

    def session_ended(self, live: AssistSession) -> None:
        """Nobody waits for the session's last demo to be acknowledged any more."""
        self._acks.pop(live.demo_id, None)

    def on_learner_alive(self, sample: zenoh.Sample) -> None:
        """A goal-learner's liveliness token came (the outbox is sent at once) or went."""
        if sample.kind == zenoh.SampleKind.DELETE:
            self._learners.discard(str(sample.key_expr))
        else:
            self._learners.add(str(sample.key_expr))
            self._wake.set()

    def stop(self, deadline: float) -> None:
        """Write what the demo thread holds, then stop delivering: a delivery in flight is
        abandoned (sent again) no later than `deadline` (time.monotonic())."""
        self._writer.shutdown(wait=True)
        self._stopping.set()
        self._wake.set()
        self._delivery.join(timeout=max(0.1, deadline - time.monotonic()))

    def _header(self, live: AssistSession, outcome: str, at_goal: int | None, ticks: int) -> dict:
        """The fields of a session's running episode's demo other than its columns."""
        return {
            "demo_id": live.demo_id,
            "user": live.user,
            "session": live.session,
            "episode": live.episode,
            "outcome": outcome,
            "at_goal": at_goal,
            "ticks": ticks,
            "dt": self.dt,
            "arbitration": live.assistant.arbitration.name,  # adaptive: the member chosen
            "clock": live.clock,
            "goals": list(live.assistant.goals.names),
            "scene": live.scene_message,
            "model_version": live.model_version,
            "camera": live.options.camera,
            "trial": live.trial,
        }

    # --- on the demo thread -----------------------------------------------------------------

    def _save_demo(self, header: dict, columns: dict[str, list]) -> None:
        """Encode a demo (on the demo thread: one json.dumps of a long episode holds the GIL
        for ~10 ms, which every other session's input would wait out), put it in the outbox,
        publish it for the session's user, and wake the delivery to the goal-learner. Raises
        if the outbox cannot take it, so that `end` says so."""
        user, session = header["user"], header["session"]
        try:
            payload = _demo_payload(header, columns)
            self.outbox.put(header["demo_id"], user, session, header["episode"], payload)
        except Exception:
            self.node.count("refused.internal")
            log.exception("user=%s session=%s demo could not be saved", user, session)
            raise
        self._wake.set()
        try:
            self.node.zenoh.put(
                keys.session_key(user, session, "demo"),
                payload,
                congestion_control=zenoh.CongestionControl.BLOCK,
            )
        except zenoh.ZError as error:  # the user misses it; the learner will not
            log.warning("user=%s session=%s demo not published: %s", user, session, error)

    def _journal_rows(self, live: AssistSession) -> None:
        """The ticks recorded since the last journal write (under live.lock)."""
        recording, first = live.recording, live.journalled
        data = journal_bytes(recording.columns, recording.widths, first, recording.ticks)
        count = recording.ticks - first
        live.journalled = recording.ticks
        self._writer.submit(
            self._guarded_write, self.outbox.journal_rows, live.demo_id, first, count, data
        )

    def _guarded_write(self, write, *args) -> None:
        try:
            write(*args)
        except Exception:
            self.node.count("journal_failures")
            if self.node._should_log(("outbox", "journal")):
                log.exception("the outbox journal could not be written")

    # --- recovery and delivery ----------------------------------------------------------------

    def _recover(self) -> None:
        """The episodes a dead assist service left running: their rows so far, as demos
        marked cut_short, into the outbox to be delivered."""
        for header, columns in self.outbox.cut_short():
            ticks = len(columns["time"])
            if ticks == 0:
                self.outbox.drop_journal(header["demo_id"])
                continue
            header = {**header, "ticks": ticks}
            self.outbox.put(
                header["demo_id"],
                header["user"],
                header["session"],
                header["episode"],
                _demo_payload(header, columns),
            )
            self.node.count("demos.cut_short")
            log.info(
                "user=%s session=%s episode=%d cut short at %d ticks: its demo is sent",
                shown(header["user"]),
                shown(header["session"]),
                header["episode"],
                ticks,
            )

    def _deliver_loop(self) -> None:
        """Send the outbox's demos to a goal-learner, oldest first, until each is
        acknowledged; wait RETRY_S after a try that got none."""
        while not self._stopping.is_set():
            self._wake.wait(RETRY_S)
            self._wake.clear()
            try:
                if not self._learners:
                    continue
                for item in self.outbox.pending():
                    if self._stopping.is_set() or not self._deliver(item):
                        break
            except Exception:
                if self._stopping.is_set():
                    return  # the outbox closed under us
                self.node.count("delivery_failures")
                if self.node._should_log(("outbox", "delivery")):
                    log.exception("demo delivery failed; it is tried again")

    def _deliver(self, item: dict) -> bool:
        """One demo to the goal-learner; False when it got no answer it can act on (the
        learner is busy or gone: the rest wait with it)."""
        demo_id = item["demo_id"]
        try:
            ack = query(
                self.node.zenoh,
                keys.learner_demo_key(item["user"], item["session"]),
                item["payload"],
                DEMO_ACK,
                ACK_TIMEOUT_S,
            )
        except ProtocolError as error:
            refused = error.code not in RETRIED_CODES
            self.outbox.failed(demo_id, str(error), refused=refused)
            if refused:
                self._acked(demo_id)
            self.node.count("demos.refused" if refused else "demos.retried")
            log.log(
                logging.WARNING if refused else logging.INFO,
                "user=%s session=%s episode=%d demo %s: %s",
                item["user"],
                item["session"],
                item["episode"],
                "refused, kept in the outbox" if refused else "not acknowledged, sent again",
                error,
            )
            return refused
        if ack["demo_id"] != demo_id:
            self.outbox.failed(demo_id, f"acknowledged as {ack['demo_id']!r}")
            return False
        self.outbox.delivered(demo_id)
        self._acked(demo_id)
        self.node.count("demos.duplicate_acks" if ack["duplicate"] else "demos.delivered")
        return True

    def _acked(self, demo_id: str) -> None:
        event = self._acks.pop(demo_id, None)
        if event is not None:
            event.set()


def _demo_payload(header: dict, columns: dict[str, list]) -> bytes:
    """The `assist.demo/1` payload, written column by column."""
    parts = [DEMO.dump(**header)[:-1]]
    for name, values in columns.items():
        parts.append(b',"' + name.encode() + b'":' + dumps(values))
    return b"".join(parts) + b"}"
