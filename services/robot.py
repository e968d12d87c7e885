"""The robot service: owns the PyBullet worlds, one physics client per live session.

    assist serve robot -l tcp/127.0.0.1:7451

One physics thread runs every world. Real-clock sessions step at 240 Hz, paced against the
wall clock; a command arriving on `<user>/<session>/command` is validated, clamped and set as
the target of the session's next physics step; with no command for 100 ms the arm holds
still (the deadman). Simulated-clock sessions do not advance on their own: each command
for tick k runs one 10 ms control period at once and publishes the state of tick k + 1, so
simulated users may run faster than real time. State is published at 60 Hz (real clock)
or once per tick (simulated clock). Zenoh callbacks validate; PyBullet is
touched by the physics thread, by one opener thread building new worlds, and (for a
simulated-clock session, under its lock) by the thread that received its command.
"""

from __future__ import annotations

import contextlib
import logging
import sys
import threading
import time
from collections import deque
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field

import numpy as np
import zenoh

from protocols import keys
from protocols.messages import (
    COMMAND,
    EMPTY,
    ROBOT_OPEN,
    ROBOT_OPENED,
    ROBOT_RESET,
    ROBOT_STATE,
    SCENE_REPLY,
    STATE,
)
from protocols.schema import ProtocolError, dumps
from services.node import ServiceNode, reply_error, split_key
from services.wire import scene_to_message, world_state
from sim.world import World, open_world

log = logging.getLogger("assist.robot")
PHYSICS_HZ = 240.0
DEADMAN_S = 0.100
STATE_EVERY = 4  # physics steps between state messages on the real clock (60 Hz)
MAX_LINEAR_SPEED = 0.5  # m/s: twists are scaled down to this, not refused
MAX_ANGULAR_SPEED = 2.0  # rad/s
LATENCY_SAMPLES = 100_000


@dataclass
class RobotSession:
    user: str
    session: str
    world: World
    clock: str
    publisher: zenoh.Publisher
    scene: dict
    episode: int = 0
    tick: int = 0
    holding: bool = True
    last_command: float = 0.0
    steps: int = 0
    latest: dict | None = None  # the command for the next physics step (real clock)
    accepted_ms: deque = field(default_factory=lambda: deque(maxlen=LATENCY_SAMPLES))
    applied_ms: deque = field(default_factory=lambda: deque(maxlen=LATENCY_SAMPLES))
    commands: int = 0
    stale: int = 0
    lock: threading.Lock = field(default_factory=threading.Lock)

    def state(self) -> dict:
        return world_state(self.world, self.episode, self.tick, self.holding, self.clock)

    def publish(self) -> None:
        self.publisher.put(STATE.dump(**self.state()))


def clamp_twist(twist: list[float]) -> np.ndarray:
    """Scale the linear and angular parts down to the robot's Cartesian speed limits."""
    twist = np.array(twist, dtype=float)
    for part, limit in ((slice(0, 3), MAX_LINEAR_SPEED), (slice(3, 6), MAX_ANGULAR_SPEED)):
        norm = float(np.linalg.norm(twist[part]))
        if norm > limit:
            twist[part] *= limit / norm
    return twist


class RobotService(ServiceNode):
    def __init__(self, config: zenoh.Config, users: str = "*", physics_hz: float = PHYSICS_HZ):
        """`users`: a Zenoh key-expression chunk choosing whose sessions this robot serves
        (`*` all; `a$*` names starting with a), so several robot services can share users."""
        super().__init__("robot", config)
        self.period = 1.0 / physics_hz
        self.sessions: dict[tuple[str, str], RobotSession] = {}
        self.scene_cache: dict = {}
        self.cond = threading.Condition()
        self.tasks: list = []
        self.opener = ThreadPoolExecutor(1, thread_name_prefix="robot-open")
        self.overruns = 0
        self._commands = self.session.declare_subscriber(
            f"{keys.PREFIX}/{users}/*/command", self._on_command
        )
        self._control = self.session.declare_queryable(
            f"{keys.PREFIX}/@robot/{users}/*/*", self._on_control
        )
        self._scene = self.session.declare_queryable(
            f"{keys.PREFIX}/{users}/*/scene", self._on_scene
        )
        self.announce()

    # --- zenoh callbacks (validate and queue only) ------------------------------------------

    def _on_command(self, sample: zenoh.Sample) -> None:
        now_ns = time.time_ns()
        key = str(sample.key_expr)
        user, session = split_key(key)
        try:
            keys.parse_session_key(key)
            command = COMMAND.parse(sample.payload.to_bytes())
            robot = self.sessions.get((user, session))
            if robot is None:
                raise ProtocolError("unknown_session", f"no robot session {user}/{session}")
            if command["episode"] != robot.episode:
                robot.stale += 1  # a command for an episode already reset: not an error
                return
            if command["twist"] is None and command["joints"] is None:
                raise ProtocolError("wrong_schema", "a command needs `twist` or `joints`")
            if command["joints"] is not None:
                joints = np.array(command["joints"])
                world = robot.world
                if np.any(joints < world.lower) or np.any(joints > world.upper):
                    raise ProtocolError(
                        "out_of_range",
                        f"joints {joints.round(3).tolist()} outside the limits "
                        f"{world.lower.round(3).tolist()} .. {world.upper.round(3).tolist()}",
                    )
                command["joints"] = joints
            else:
                command["twist"] = clamp_twist(command["twist"])
        except ProtocolError as error:
            self.refuse(error, key, user, session)
            return
        self.count("commands")
        robot.commands += 1
        if command["sent_ns"] is not None:
            robot.accepted_ms.append((now_ns - command["sent_ns"]) / 1e6)
        if robot.clock == "sim":
            # at once, on this thread: a hand-off to the physics thread would cost a
            # thread wake-up per tick, and the lockstep waits on every one of them
            with robot.lock:
                self._guarded(self._advance_sim, robot, command)
        else:
            robot.latest = command

    def _on_control(self, query: zenoh.Query) -> None:
        key = str(query.key_expr)
        try:
            user, session, verb = keys.parse_robot_key(key)
            payload = query.payload.to_bytes() if query.payload is not None else b""
            if verb == "open":
                request = ROBOT_OPEN.parse(payload)
                self.opener.submit(self._open, query, user, session, request)
                return
            if verb == "reset":
                request = ROBOT_RESET.parse(payload)
            else:
                request = EMPTY.parse(payload) if payload else {}
            if (user, session) not in self.sessions:
                raise ProtocolError("unknown_session", f"no robot session {user}/{session}")
        except ProtocolError as error:
            self.count(f"refused.{error.code}")
            with query:
                reply_error(query, error, self.service)
            return
        if verb == "stats":  # figures only, no PyBullet: answer here, not on the physics thread
            self._reply_for(query, user, session, lambda r: dumps(self.session_stats(r)))
            return
        self._queue(lambda: self._answer(query, user, session, verb, request))

    def _on_scene(self, query: zenoh.Query) -> None:
        """A session's scene, for whoever joins late (a viewer, a logger)."""
        user, session = split_key(str(query.key_expr))
        self._reply_for(query, user, session, lambda r: SCENE_REPLY.dump(scene=r.scene))

    def _reply_for(self, query: zenoh.Query, user, session, body) -> None:
        """Answer with `body(robot_session)`, or unknown_session."""
        robot = self.sessions.get((user, session))
        with query:
            if robot is None:
                error = ProtocolError("unknown_session", f"no robot session {user}/{session}")
                reply_error(query, error, self.service)
            else:
                query.reply(query.key_expr, body(robot))

    def _queue(self, task) -> None:
        with self.cond:
            self.tasks.append(task)
            self.cond.notify()

    # --- work done off the callbacks -------------------------------------------------------

    def _open(self, query: zenoh.Query, user: str, session: str, request: dict) -> None:
        """Build the world on the opener thread, then hand it to the physics thread."""
        try:
            world = open_world(
                request["seed"], request["difficulty"], request["min_goals"], cache=self.scene_cache
            )
        except Exception as exc:  # a scene that cannot be built: the request fails, not us
            log.exception("user=%s session=%s open failed", user, session)
            with query:
                reply_error(query, ProtocolError("internal", str(exc)), self.service)
            return
        # BLOCK, not DROP: on the simulated clock a dropped state would stall the lockstep
        publisher = self.session.declare_publisher(
            keys.session_key(user, session, "state"),
            express=True,
            congestion_control=zenoh.CongestionControl.BLOCK,
        )
        robot = RobotSession(
            user, session, world, request["clock"], publisher, scene_to_message(world.scene)
        )
        robot.episode = request["episode"]
        resume = request["resume"]
        if resume is not None:
            world.restore(np.array(resume["joints"]), resume["time"])
            robot.tick, robot.episode = resume["tick"], resume["episode"]

        def install() -> None:
            old = self.sessions.pop((user, session), None)
            if old is not None:
                old.world.close()
                old.publisher.undeclare()
            self.sessions[(user, session)] = robot
            log.info(
                "user=%s session=%s opened seed=%s difficulty=%s clock=%s resume=%s",
                user,
                session,
                request["seed"],
                request["difficulty"],
                robot.clock,
                resume is not None,
            )
            with query:
                query.reply(
                    query.key_expr,
                    ROBOT_OPENED.dump(scene=robot.scene, state=robot.state()),
                )

        self._queue(install)

    def _answer(self, query: zenoh.Query, user: str, session: str, verb: str, request) -> None:
        robot = self.sessions.get((user, session))
        with query, robot.lock if robot is not None else contextlib.nullcontext():
            if robot is None:
                error = ProtocolError("unknown_session", f"no robot session {user}/{session}")
                reply_error(query, error, self.service)
                return
            if verb == "reset":
                robot.world.reset()
                robot.episode, robot.tick, robot.steps = request["episode"], 0, 0
                robot.holding, robot.latest = True, None
                query.reply(query.key_expr, ROBOT_STATE.dump(state=robot.state()))
            elif verb == "close":
                del self.sessions[(user, session)]
                robot.world.close()
                robot.publisher.undeclare()
                log.info("user=%s session=%s closed", user, session)
                query.reply(query.key_expr, dumps({}))

    def session_stats(self, robot: RobotSession) -> dict:
        return {
            "user": robot.user,
            "session": robot.session,
            "commands": robot.commands,
            "stale": robot.stale,
            "accepted_ms": list(robot.accepted_ms),
            "applied_ms": list(robot.applied_ms),
        }

    def stats(self) -> dict:
        out = super().stats()
        out["sessions"] = [f"{u}/{s}" for u, s in list(self.sessions)]
        out["overruns"] = self.overruns
        return out

    # --- the physics thread ----------------------------------------------------------------

    def _apply(self, robot: RobotSession, command: dict) -> None:
        if command["joints"] is not None:
            robot.world.control_joints(command["joints"], command["close"])
        else:
            robot.world.control(command["twist"], command["close"])
        robot.holding = False
        robot.last_command = time.monotonic()
        if command["sent_ns"] is not None:
            robot.applied_ms.append((time.time_ns() - command["sent_ns"]) / 1e6)

    def _advance_sim(self, robot: RobotSession, command: dict) -> None:
        """One control period of a simulated-clock session, then its state."""
        if (user_session := (robot.user, robot.session)) not in self.sessions:
            return
        if command["episode"] != robot.episode:
            robot.stale += 1
            return
        if command["tick"] != robot.tick:
            error = ProtocolError(
                "out_of_order", f"command for tick {command['tick']}, robot is at {robot.tick}"
            )
            self.refuse(error, keys.session_key(*user_session, "command"), *user_session)
            return
        self._apply(robot, command)
        world = robot.world
        world.time += world.control_dt
        while world.physics_time + 1e-9 < world.time:
            world.step_physics()
        robot.tick += 1
        robot.publish()

    def _step_real(self, robot: RobotSession, now: float) -> None:
        command, robot.latest = robot.latest, None
        if command is not None:
            self._apply(robot, command)
            robot.tick += 1
        elif not robot.holding and now - robot.last_command > DEADMAN_S:
            robot.world.hold()
            robot.holding = True
            self.count("deadman")
        robot.world.step_physics()
        robot.world.time = robot.world.physics_time
        robot.steps += 1
        if robot.steps % STATE_EVERY == 0:
            robot.publish()

    def run(self, stop: threading.Event) -> None:
        """The physics loop, until `stop` is set."""
        next_step = time.monotonic()
        while not stop.is_set():
            real = [r for r in self.sessions.values() if r.clock == "real"]
            with self.cond:
                if not self.tasks:
                    wait = next_step - time.monotonic() if real else 0.05
                    if wait > 0:
                        self.cond.wait(min(wait, 0.05))
                tasks, self.tasks = self.tasks, []
            for task in tasks:
                self._guarded(task)
            if tasks:  # a task may have opened or closed a session
                real = [r for r in self.sessions.values() if r.clock == "real"]
            now = time.monotonic()
            if not real:
                next_step = now
            elif now >= next_step:
                for robot in real:
                    self._guarded(self._step_real, robot, now)
                next_step += self.period
                if now - next_step > 0.05:  # far behind: skip ahead, do not spiral
                    self.overruns += 1
                    next_step = now + self.period

    def _guarded(self, task, *args) -> None:
        try:
            task(*args)
        except Exception:
            self.count("refused.internal")
            log.exception("physics task failed; the service goes on")

    def close(self) -> None:
        try:
            self._commands.undeclare()
            self._control.undeclare()
            self._scene.undeclare()
            self.opener.shutdown(wait=True, cancel_futures=True)
            for robot in self.sessions.values():
                robot.world.close()
            self.sessions.clear()
        finally:
            super().close()


def serve(config: zenoh.Config, users: str = "*", stop: threading.Event | None = None) -> None:
    stop = stop or threading.Event()
    sys.setswitchinterval(0.0002)  # a physics loop must not delay command callbacks by 5 ms
    with RobotService(config, users) as robot:
        log.info("service=robot instance=%s up", robot.instance)
        robot.run(stop)
