"""One user's session as the assist service holds it, and what happens to it on each input:
the assistance tick (learners/assist/assistance.py), the command to the robot, the belief to the
user, the tick into the episode's recording.

The service (services/assist.py) owns the sessions' life: starting, episodes, ending,
the robot and the clients coming and going. A session's methods run under its `lock`.
"""

from __future__ import annotations

import threading
import time
from dataclasses import InitVar, dataclass, field
from typing import ClassVar

import numpy as np
import zenoh

from learners.assist.arbitration import Arbitration
from learners.assist.assistance import Assistant, Recording
from learners.base.scene import Scene
from learners.costs.goal_learning import predictor_for
from protocols import keys
from protocols.messages import BELIEF, COMMAND, SESSION_RECORD, STATE, SessionOptions
from protocols.schema import ProtocolError
from services.node import TokenBucket

CONTROL_HZ = 100.0
# a real-clock session's inputs: a burst of INPUT_BURST, then INPUT_RATE_HZ a second (4x the
# rate the control runs at); past it an input is refused with over_quota before it is read
INPUT_BURST = 200
INPUT_RATE_HZ = 4 * CONTROL_HZ
MAX_REAL_DT = 0.05
MAX_TICKS_AHEAD = 1  # simulated clock: an input may name the tick after the robot's newest


class TickedRecording(Recording):
    """An episode's recording in the service: each tick's dt too, the one its belief was
    updated with (measured on the real clock; assist.demo/1 `tick_dt`), so that the demo's
    replay is the live predictor on either clock."""

    WIDTHS: ClassVar[dict[str, int]] = {**Recording.WIDTHS, "tick_dt": 1}

    def add_tick(self, dt: float, *row) -> None:
        """One tick (Recording.add's row) and its dt."""
        self.add(*row)
        self.columns["tick_dt"].append(dt)


@dataclass
class AssistSession:
    """One user's session: its Assistant, the robot's newest state, the running episode's
    recording, and where its client's inputs have got to. Made, it publishes on its
    `command` and `belief` keys of `zsession`."""

    zsession: InitVar[zenoh.Session]
    user: str
    session: str
    options: SessionOptions
    scene: Scene
    scene_message: dict
    assistant: Assistant
    state: dict
    state_sub: zenoh.Subscriber
    model_version: int | None
    arbitration_spec: str
    started_at: str
    policy: str  # the P it has: the one asked for, or the optimised P for want of a model
    observer_version: int | None  # the observer model a legible P was made for
    difficulty: float  # the scene's prior on task difficulty (learners/assist/adaptive.py)
    episode: int = 0
    trial: dict | None = None  # the running episode's (its target; the robot made wrong)
    over: bool = False
    robot_lost: bool = False
    pending: dict | None = None
    last_input: float | None = None
    last_command: bytes | None = None
    last_command_tick: int = -1
    recording: TickedRecording | None = None
    demo_id: str = ""
    journalled: int = 0  # ticks of the running episode in the outbox's journal
    last_seq: int = -1  # the newest input seq handled
    barrier: int = -1  # inputs up to this seq were sent before the episode began: stale
    leased: bool = False  # its client holds a lease (liveliness token)
    inputs: TokenBucket = field(default_factory=lambda: TokenBucket(INPUT_BURST, INPUT_RATE_HZ))
    last_demo_acked: threading.Event | None = None  # set once the learner acknowledges it
    last_activity: float = field(default_factory=time.monotonic)
    lock: threading.Lock = field(default_factory=threading.Lock)

    def __post_init__(self, zsession: zenoh.Session) -> None:
        self.handled = threading.Condition(self.lock)  # an input's seq was handled
        self.command_pub = zsession.declare_publisher(
            keys.session_key(self.user, self.session, "command"),
            express=True,
            congestion_control=zenoh.CongestionControl.BLOCK,
        )
        self.belief_pub = zsession.declare_publisher(
            keys.session_key(self.user, self.session, "belief"), express=True
        )
        if self.recording is None:
            self.recording = TickedRecording(len(self.scene.objects))
        if self.episode == 0:
            self.trial = self.options.trial

    @property
    def clock(self) -> str:
        return self.options.clock

    def undeclare(self) -> None:
        """The session's keys freed, its P's planning stopped."""
        for handle in (self.state_sub, self.command_pub, self.belief_pub):
            handle.undeclare()
        self.assistant.close()

    def next_episode(
        self, state: dict, spec: str, arbitration: Arbitration, weights, version, routes: bool
    ) -> None:
        """The next episode begins at the robot's `state`, with `arbitration` (`spec` asked
        for it) and the user's model `version` (a new one, learned from the last demo, is
        used at once: `weights`, along `routes` or straight lines)."""
        self.episode += 1
        self.arbitration_spec, self.assistant.arbitration = spec, arbitration
        if version != self.model_version:
            self.assistant.predictor = predictor_for(self.scene, weights, routes)
            self.model_version = version
        self.state, self.pending, self.last_input = state, None, None
        self.assistant.reset()
        self.recording, self.over = TickedRecording(len(self.scene.objects)), False

    def wait_for_inputs(self, after: int | None, timeout: float) -> bool:
        """Wait until the inputs the client sent before a query (up to seq `after`) are
        handled; any of them still to come afterwards belongs to the episode before. False:
        some were not seen within `timeout` (the query goes on)."""
        if after is None:
            return True
        seen = self.handled.wait_for(lambda: self.last_seq >= after, timeout)
        self.barrier = max(self.barrier, after)
        return seen

    def input_handled(self, seq: int | None) -> None:
        """An input is done with: wake a query waiting for it."""
        if seq is not None and seq > self.last_seq:
            self.last_seq = seq
            self.handled.notify_all()

    def for_this_tick(self, message: dict) -> bool:
        """Simulated clock: whether an input is for the robot's tick now (False: for the
        next one, held until its state comes); refused for any other tick."""
        tick, now = message["tick"], self.state["tick"]
        if tick is None:
            raise ProtocolError("wrong_schema", "a simulated-clock input needs tick")
        if tick < now or tick > now + MAX_TICKS_AHEAD:
            raise ProtocolError(
                "out_of_order",
                f"input for tick {tick}, the robot is at {now}: answer each state's tick",
            )
        if tick > now:
            self.pending = message
            return False
        return True

    def take_newest_state(self) -> ProtocolError | None:
        """Real clock: the newest state from the ring, if one came; a malformed one is left
        (the input goes on with the state before) and returned, for its sender to hear."""
        sample = self.state_sub.try_recv()
        if sample is None:
            return None
        try:
            state = STATE.parse(sample.payload.to_bytes())
        except ProtocolError as error:
            return error
        if state["episode"] == self.episode:
            self.state = state
        return None

    def tick(self, message: dict) -> None:
        """One assistance tick for one input that is not a close: the command to the robot,
        the belief to the user, the tick into the recording."""
        state = self.state
        if self.clock == "sim":
            dt = 1.0 / CONTROL_HZ
        else:
            now = time.monotonic()
            dt = 1.0 / CONTROL_HZ if self.last_input is None else now - self.last_input
            dt, self.last_input = min(max(dt, 0.0), MAX_REAL_DT), now
        position, orientation = np.array(state["position"]), np.array(state["orientation"])
        user_twist = np.array(message["linear"] + message["angular"])
        joints = np.array(state["joints"])
        step = self.assistant.step(position, orientation, user_twist, dt, joints)
        self.command(step.twist, close=False, sent_ns=message["sent_ns"])
        self.belief_pub.put(
            BELIEF.dump(
                episode=self.episode,
                tick=state["tick"],
                posterior=step.posterior.tolist(),
                predicted=step.predicted,
                confidence=float(step.confidence),
                alpha=float(step.alpha),
                status="assisting",
            )
        )
        self.recording.add_tick(
            dt, state["time"], position, orientation, user_twist, step, joints, state["aperture"]
        )

    def command(self, twist, close: bool, sent_ns) -> None:
        """A command to the robot, kept to be sent again after the robot comes back."""
        tick = self.state["tick"] if self.clock == "sim" else self.recording.ticks
        body = {
            "episode": self.episode,
            "tick": tick,
            "twist": np.asarray(twist).tolist(),
            "close": close,
        }
        if sent_ns is not None:
            body["sent_ns"] = sent_ns
        payload = COMMAND.dump(**body)
        self.last_command, self.last_command_tick = payload, tick
        self.command_pub.put(payload)

    def belief_over(self, status: str) -> None:
        """Tell the user the episode is not being assisted (`over`, `holding`)."""
        posterior = self.assistant.predictor.posterior
        self.belief_pub.put(
            BELIEF.dump(
                episode=self.episode,
                tick=self.state["tick"],
                posterior=posterior.tolist(),
                predicted=int(np.argmax(posterior)),
                confidence=0.0,
                alpha=0.0,
                status=status,
            )
        )

    def hold(self) -> None:
        """The robot service is gone: no input is assisted until it is back."""
        with self.lock:
            self.robot_lost, self.pending = True, None
        self.belief_over("holding")

    def resume(self, state: dict) -> None:
        """The robot reopened the world at `state`; on the simulated clock the command for
        its tick, if one was sent, again (the robot that went may not have had it)."""
        with self.lock:
            self.state, self.robot_lost, self.last_input = state, False, None
            resend = self.clock == "sim" and self.last_command_tick == state["tick"]
            if resend and self.last_command is not None:
                self.command_pub.put(self.last_command)

    def goal_reached(self) -> int | None:
        """The goal whose grasp the hand is at now, if any."""
        state = self.state
        return self.assistant.goal_at(np.array(state["position"]), np.array(state["orientation"]))

    def record_message(self, ended_at: str | None) -> bytes:
        """The session's record for the store (assist.session_record/1): at its start
        (`ended_at` None) and again at its end."""
        options = self.options
        return SESSION_RECORD.dump(
            user=self.user,
            session=self.session,
            seed=options.seed,
            difficulty=options.difficulty,
            arbitration=options.arbitration,
            policy=self.policy,
            clock=options.clock,
            scene=self.scene_message,
            started_at=self.started_at,
            ended_at=ended_at,
            outcome="running" if ended_at is None else "ended",
            episodes=self.episode + 1,
            camera=options.camera,
        )


def state_subscriber(zsession: zenoh.Session, user: str, session: str, clock: str, on_state):
    """The session's `state` subscriber. Simulated clock: `on_state` called back, since a
    held-back input waits for its state. Real clock: a one-slot ring read at each input
    (AssistSession.take_newest_state), so the ~60 states a second cost no Python call each
    (the robot's newest state is all an input needs)."""
    key = keys.session_key(user, session, "state")
    if clock == "sim":
        return zsession.declare_subscriber(key, on_state)
    return zsession.declare_subscriber(key, zenoh.handlers.RingChannel(1))
