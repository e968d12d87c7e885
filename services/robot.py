"""The robot service: owns the PyBullet worlds, one physics client per live session.

    assist serve robot -l tcp/127.0.0.1:7451

One physics thread runs every world. Real-clock sessions step at 240 Hz, paced against the
wall clock; a command arriving on `<user>/<session>/command` is validated, clamped and set as
the target of the session's next physics step (covering the physics time since the last,
so a burst moves the arm no faster); with no command for 40 ms the arm holds still (the
deadman: still within 100 ms of the last command). Joint velocities, positions and the
hand's speed are held to their limits (sim/world.py) whatever arrives. Simulated-clock
sessions do not advance on their own: each command for tick k runs one 10 ms control
period at once and publishes the state of tick k + 1, so simulated users may run faster
than real time. State is published at 60 Hz (real clock) or once per tick (simulated
clock). A world whose owner's liveliness goes (the assist or legibility service that
opened it) is freed. Zenoh callbacks validate;
PyBullet is touched by the physics thread, by one opener thread building new worlds, and (for a
simulated-clock session, under its lock) by the thread that received its command.
"""

from __future__ import annotations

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
    ROBOT_ADOPT,
    ROBOT_OPEN,
    ROBOT_OPENED,
    ROBOT_RESET,
    ROBOT_STATE,
    SCENE_REPLY,
    STATE,
)
from protocols.pacing import PHYSICS_HZ, CycleTimer
from protocols.schema import ProtocolError, dumps
from services.node import ServiceNode, resident_mb, shown
from sim.scenes import OBJECT_COUNTS
from sim.world import MAX_HAND_SPEED, World, open_world

log = logging.getLogger("assist.robot")
DEADMAN_S = 0.040  # no command for this long: hold (4 inputs missed; still well within 100 ms)
REAL_CLOCK_SWITCH_S = 0.0002  # the interpreter's switch interval while real-clock worlds step
STATE_EVERY = 4  # physics steps between state messages on the real clock (60 Hz)
MAX_LINEAR_SPEED = MAX_HAND_SPEED  # m/s: twists are scaled down to this, not refused
MAX_ANGULAR_SPEED = 2.0  # rad/s
LATENCY_SAMPLES = 100_000
# a service instance gone: its worlds are kept this long for another instance to adopt
# (`@robot/.../adopt`, services/owners.py), then freed
ADOPT_S = 3.0
MAX_MEMORY_MB = 8000.0  # the robot's resident memory past which it opens no new world


@dataclass
class RobotSession:
    user: str
    session: str
    world: World
    clock: str
    publisher: zenoh.Publisher
    scene: dict
    owner: str | None = None  # the service instance whose session it is
    episode: int = 0
    tick: int = 0
    holding: bool = True
    last_command: float = 0.0
    applied_at: float = -1.0  # physics time of the last applied command
    steps: int = 0
    latest: dict | None = None  # the command for the next physics step (real clock)
    accepted_ms: deque = field(default_factory=lambda: deque(maxlen=LATENCY_SAMPLES))
    applied_ms: deque = field(default_factory=lambda: deque(maxlen=LATENCY_SAMPLES))
    commands: int = 0
    stale: int = 0
    lock: threading.Lock = field(default_factory=threading.Lock)

    def state(self) -> dict:
        """The `assist.state/1` body: what every client sees of the arm."""
        world = self.world
        hand = world.hand()
        return {
            "episode": self.episode,
            "tick": self.tick,
            "time": float(world.time),
            "joints": world.joint_positions().tolist(),
            "position": hand.position.tolist(),
            "orientation": hand.orientation.tolist(),
            "linear_velocity": hand.linear_velocity.tolist(),
            "aperture": float(hand.aperture),
            "holding": self.holding,
            "clock": self.clock,
        }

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
    """Owns the PyBullet worlds: one physics client per session, stepped by one physics
    thread (real clock) or by each command (simulated clock).

    Subscribes to the sessions' `command` (of the users it serves). Answers the assist
    service's `@robot/<user>/<session>/open|reset|close|stats` and anyone's
    `<user>/<session>/scene`. Publishes each session's `state` and `error`."""

    def __init__(
        self,
        config: zenoh.Config,
        users: str = "*",
        physics_hz: float = PHYSICS_HZ,
        max_memory_mb: float = MAX_MEMORY_MB,
    ):
        """`users`: a Zenoh key-expression chunk choosing whose sessions this robot serves
        (`*` all; `a$*` names starting with a), so several robot services can share users;
        `max_memory_mb`: past this much resident memory, no new world is opened."""
        self.max_memory_mb = max_memory_mb
        super().__init__("robot", config)
        self.timer = CycleTimer(1.0 / physics_hz)
        self.sessions: dict[tuple[str, str], RobotSession] = {}
        self.scene_cache: dict = {}
        self.cond = threading.Condition()
        self.tasks: list = []
        self.opener = ThreadPoolExecutor(1, thread_name_prefix="robot-open")
        self._commands = self.zenoh.declare_subscriber(
            keys.every_session("command", users), self.guard(self._on_command)
        )
        self._control = self.zenoh.declare_queryable(keys.every_robot_key(users), self._on_control)
        self._scene = self.zenoh.declare_queryable(
            keys.every_session("scene", users), self.query_guard(self._scene_of)
        )
        self.gone: set[str] = set()  # service instances whose liveliness went
        self._owners = self.zenoh.liveliness().declare_subscriber(
            keys.every_alive(), self._on_owner_alive, history=True
        )
        self.announce()

    # --- zenoh callbacks (validate and queue only) ------------------------------------------

    def _on_command(self, sample: zenoh.Sample) -> None:
        now_ns = time.time_ns()
        user, session, _ = keys.parse_session_key(str(sample.key_expr))
        command = COMMAND.parse(sample.payload.to_bytes())
        robot = self.sessions.get((user, session))
        if robot is None:
            raise ProtocolError("unknown_session", f"no robot session {user}/{session}")
        if command["episode"] != robot.episode:
            robot.stale += 1  # a command for an episode already reset: not an error
            return
        if command["twist"] is None and command["joints"] is None:
            raise ProtocolError("wrong_schema", "a command needs `twist` or `joints`")
        if command["aperture"] is not None and command["joints"] is None:
            raise ProtocolError("wrong_schema", "`aperture` goes with `joints`, not a twist")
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
        """Validate at once; open on the opener thread, reset and close on the physics
        thread, which answer when done; stats (figures, no PyBullet) here."""
        try:
            user, session, verb = keys.parse_robot_key(str(query.key_expr))
            payload = query.payload.to_bytes() if query.payload is not None else b""
            if verb == "open":
                request = ROBOT_OPEN.parse(payload)
                check_min_goals(request["difficulty"], request["min_goals"])
                self.opener.submit(self._open, query, user, session, request)
                return
            if verb == "adopt":
                request = ROBOT_ADOPT.parse(payload)
                self._robot_session(user, session)  # unknown_session at once
                adopt = lambda key, payload: self._adopt(user, session, request["owner"])  # noqa: E731
                self._queue(lambda: self.answer(query, adopt))
                return
            if verb == "reset":
                request = ROBOT_RESET.parse(payload)
            else:  # close and stats take assist.empty/1 or no payload
                request = EMPTY.parse(payload) if payload else {}
            robot = self._robot_session(user, session)
            if verb == "stats":
                self.answer(query, lambda key, payload: dumps(self.session_stats(robot)))
                return
        except Exception as error:  # a ProtocolError is refused by its code; others `internal`
            self.refuse_query(query, error)
            return
        work = lambda key, payload: self._reset_or_close(user, session, verb, request)  # noqa: E731
        self._queue(lambda: self.answer(query, work))

    def _robot_session(self, user: str, session: str) -> RobotSession:
        robot = self.sessions.get((user, session))
        if robot is None:
            raise ProtocolError("unknown_session", f"no robot session {user}/{session}")
        return robot

    def _scene_of(self, key: str, payload: bytes) -> bytes:
        """A session's scene, for whoever joins late (a viewer, a logger)."""
        user, session, _ = keys.parse_session_key(key)
        return SCENE_REPLY.dump(scene=self._robot_session(user, session).scene)

    def _on_owner_alive(self, sample: zenoh.Sample) -> None:
        """A service gone (the assist service, the legibility service): after ADOPT_S,
        free the worlds of its sessions that no other instance adopted meanwhile (nobody
        will close them)."""
        try:
            _, instance = keys.parse_alive_key(str(sample.key_expr))
        except ProtocolError:
            return
        if sample.kind != zenoh.SampleKind.DELETE:
            self.gone.discard(instance)
            return
        self.gone.add(instance)
        later = threading.Timer(
            ADOPT_S, self._queue, args=(lambda: self._free_worlds_of(instance),)
        )
        later.daemon = True
        later.start()

    def _adopt(self, user: str, session: str, owner: str) -> bytes:
        """Another instance takes a session over (on the physics thread): the world as it
        is, now `owner`'s; refused while the owner it has is alive."""
        robot = self._robot_session(user, session)
        if robot.owner != owner and robot.owner not in self.gone:
            raise ProtocolError(
                "out_of_range", f"session {user}/{session} is open for another service"
            )
        robot.owner = owner
        self.count("adopted")
        log.info("user=%s session=%s adopted by %s", user, session, shown(owner))
        return ROBOT_OPENED.dump(scene=robot.scene, state=robot.state())

    def _free_worlds_of(self, owner: str) -> None:
        """Close every world a service instance opened (on the physics thread)."""
        for robot in [r for r in self.sessions.values() if r.owner == owner]:
            with robot.lock:
                self._drop(robot)
            self.count("freed")
            log.info(
                "user=%s session=%s freed: its service %s is gone",
                robot.user,
                robot.session,
                shown(owner),
            )

    def _drop(self, robot: RobotSession) -> None:
        """Forget a session and free its world (on the physics thread, under its lock)."""
        if self.sessions.get((robot.user, robot.session)) is robot:
            del self.sessions[(robot.user, robot.session)]
        robot.world.close()
        robot.publisher.undeclare()

    def _queue(self, task) -> None:
        with self.cond:
            self.tasks.append(task)
            self.cond.notify()

    # --- work done off the callbacks -------------------------------------------------------

    def _open(self, query: zenoh.Query, user: str, session: str, request: dict) -> None:
        """Build the world on the opener thread, then hand it to the physics thread; none
        past the memory quota (a world is 70-90 MB)."""
        held = resident_mb()
        if held > self.max_memory_mb:
            log.warning("user=%s session=%s open refused: %.0f MB held", user, session, held)
            error = ProtocolError(
                "over_quota", f"the robot holds {held:.0f} MB, past its {self.max_memory_mb:.0f}"
            )
            self.refuse_query(query, error)
            return
        try:
            world = open_world(
                request["seed"], request["difficulty"], request["min_goals"], cache=self.scene_cache
            )
        except (ValueError, RuntimeError) as exc:  # no such scene: the request fails, not us
            log.warning("user=%s session=%s open refused: %s", user, session, exc)
            self.refuse_query(query, ProtocolError("out_of_range", str(exc)))
            return
        except Exception as exc:  # logged with its traceback, answered `internal`
            self.refuse_query(query, exc)
            return
        # BLOCK, not DROP: on the simulated clock a dropped state would stall the lockstep
        publisher = self.zenoh.declare_publisher(
            keys.session_key(user, session, "state"),
            express=True,
            congestion_control=zenoh.CongestionControl.BLOCK,
        )
        robot = RobotSession(
            user, session, world, request["clock"], publisher, world.scene.to_dict()
        )
        robot.owner = request["owner"]
        robot.episode = request["episode"]
        resume = request["resume"]
        if resume is not None:
            world.resume(np.array(resume["joints"]), resume["time"])
            robot.tick, robot.episode = resume["tick"], resume["episode"]

        def install() -> None:
            old = self.sessions.get((user, session))
            if old is not None and old.owner != robot.owner:  # not its own to replace
                world.close()
                publisher.undeclare()
                error = ProtocolError(
                    "out_of_range", f"session {user}/{session} is open for another service"
                )
                self.refuse_query(query, error)
                return
            if old is not None:
                del self.sessions[(user, session)]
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
            opened = ROBOT_OPENED.dump(scene=robot.scene, state=robot.state())
            self.answer(query, lambda key, payload: opened)

        self._queue(install)

    def _reset_or_close(self, user: str, session: str, verb: str, request: dict) -> bytes:
        """Reset or close a session's world (on the physics thread)."""
        robot = self._robot_session(user, session)
        with robot.lock:
            if verb == "reset":
                robot.world.reset()
                robot.episode, robot.tick, robot.steps = request["episode"], 0, 0
                robot.holding, robot.latest, robot.applied_at = True, None, -1.0
                return ROBOT_STATE.dump(state=robot.state())
            self._drop(robot)
            log.info("user=%s session=%s closed", robot.user, robot.session)
            return dumps({})

    def session_stats(self, robot: RobotSession) -> dict:
        return {
            "user": robot.user,
            "session": robot.session,
            "commands": robot.commands,
            "stale": robot.stale,
            "guarded_steps": robot.world.guarded_steps,
            "accepted_ms": list(robot.accepted_ms),
            "applied_ms": list(robot.applied_ms),
        }

    def stats(self) -> dict:
        out = super().stats()
        out["sessions"] = [f"{u}/{s}" for u, s in list(self.sessions)]
        out["overruns"] = self.timer.skipped
        return out

    # --- the physics thread ----------------------------------------------------------------

    def _apply(self, robot: RobotSession, command: dict) -> None:
        world = robot.world
        dt = None  # the simulated clock: a control period per command
        if robot.clock == "real":  # a command covers the physics time since the last one
            since = world.physics_time - robot.applied_at
            dt = min(max(since, world.physics_dt), world.control_dt)
        if command["joints"] is not None:
            world.control_joints(command["joints"], command["close"], dt, command["aperture"])
        else:
            world.control(command["twist"], command["close"], dt)
        robot.applied_at = world.physics_time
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
        """The physics loop, until `stop` is set: tasks as they come, and every real-clock
        world stepped once a physics period (a late loop skips ahead rather than spiral)."""
        timer = self.timer
        shared, stepping = sys.getswitchinterval(), False
        while not stop.is_set():
            real = [r for r in self.sessions.values() if r.clock == "real"]
            if stepping != bool(real):
                # while real-clock worlds step, this loop must not hold a command's callback
                # up for Python's 5 ms; without them the callbacks step their own worlds,
                # and a short interval only costs them (docs/performance.md)
                stepping = bool(real)
                sys.setswitchinterval(REAL_CLOCK_SWITCH_S if stepping else shared)
            with self.cond:
                if not self.tasks:
                    wait = timer.remaining() if real else 0.05
                    if wait > 0:
                        self.cond.wait(min(wait, 0.05))
                tasks, self.tasks = self.tasks, []
            for task in tasks:
                self._guarded(task)
            if tasks:  # a task may have opened or closed a session
                real = [r for r in self.sessions.values() if r.clock == "real"]
            if not real:
                timer.restart()
            elif timer.remaining() <= 0:
                now = time.monotonic()
                for robot in real:
                    self._guarded(self._step_real, robot, now)
                timer.advance()

    def _guarded(self, task, *args) -> None:
        try:
            task(*args)
        except Exception:
            self.count("refused.internal")
            if self._should_log(("physics", "traceback")):
                log.exception("physics task failed; the service goes on")

    def close(self) -> None:
        self.closing = True  # queries still to be answered: `unavailable`
        try:
            self._commands.undeclare()
            self._control.undeclare()
            self._scene.undeclare()
            self._owners.undeclare()
            # a world being built (up to a second or more) is not waited for: its `open`
            # gets no reply, which the assist service reads as `unavailable`
            self.opener.shutdown(wait=False, cancel_futures=True)
            for key, robot in list(self.sessions.items()):
                # under its lock: a simulated-clock command may be stepping it on a Zenoh
                # thread still, and one that comes later finds the session gone
                with robot.lock:
                    self.sessions.pop(key, None)
                    robot.world.close()
        finally:
            super().close()


def check_min_goals(difficulty: str, min_goals: int) -> None:
    """Refuse at once a scene that can never be found: more goals than the kind holds."""
    most = OBJECT_COUNTS[difficulty][1]
    if min_goals > most:
        raise ProtocolError(
            "out_of_range", f"min_goals {min_goals}: a {difficulty} scene holds at most {most}"
        )


def serve(
    config: zenoh.Config,
    stop: threading.Event | None = None,
    users: str = "*",
    max_memory_mb: str | float = MAX_MEMORY_MB,
) -> None:
    stop = stop or threading.Event()
    with RobotService(config, users, max_memory_mb=float(max_memory_mb)) as robot:
        log.info("service=robot instance=%s up", robot.instance)
        robot.run(stop)
