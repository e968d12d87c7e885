"""The robot service's physics loop and the interpreter: Python's switch interval is short
only while real-clock worlds step (services/robot.py REAL_CLOCK_SWITCH_S)."""

import sys
import threading

import zenoh

from protocols import keys
from protocols.messages import ROBOT_OPEN, ROBOT_OPENED, STATS
from services import robot as robot_service
from services.bus import query, zenoh_config
from services.ports import reserve_ports
from services.robot import RobotService
from tests.services.conftest import until


def _gone_round(robot: RobotService) -> bool:
    """Whether the physics loop has taken a task queued now: it has set the interval for
    the sessions open before it."""
    taken = threading.Event()
    robot._queue(taken.set)
    return taken.wait(10)


def _switching_every(seconds: float) -> bool:
    return abs(sys.getswitchinterval() - seconds) < 1e-6  # kept in microseconds


def _open(zsession: zenoh.Session, session: str, clock: str) -> None:
    body = ROBOT_OPEN.dump(seed=0, difficulty="easy", clock=clock, min_goals=2, owner="tester")
    query(zsession, keys.robot_key("u", session, "open"), body, ROBOT_OPENED, 10.0)


def test_the_switch_interval_is_short_only_while_a_real_clock_world_steps():
    shared = sys.getswitchinterval()
    short = robot_service.REAL_CLOCK_SWITCH_S
    with reserve_ports(1) as lease, RobotService(zenoh_config(listen=lease.endpoints())) as robot:
        stop = threading.Event()
        loop = threading.Thread(target=robot.run, args=(stop,))
        loop.start()
        try:
            with zenoh.open(zenoh_config(connect=lease.endpoints())) as zsession:
                _open(zsession, "on-the-sim-clock", "sim")
                assert _gone_round(robot) and _gone_round(robot)
                assert _switching_every(shared)
                _open(zsession, "on-the-real-clock", "real")
                assert until(lambda: _switching_every(short))
                query(zsession, keys.robot_key("u", "on-the-real-clock", "close"), b"", STATS)
                assert until(lambda: _switching_every(shared))
        finally:
            stop.set()
            loop.join(10)
    sys.setswitchinterval(shared)
