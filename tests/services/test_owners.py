"""Several assist services sharing the users (services/owners.py): one owner per user, the
same one in every instance's view, and a killed owner's sessions taken over by another."""

from __future__ import annotations

import os
import signal
import threading

import numpy as np
import pytest
import zenoh

from bench.common import every_instance_stats, robot_stats
from clients.session import SessionClient, wait_for_services
from protocols import keys
from protocols.messages import SessionOptions
from protocols.schema import ProtocolError
from protocols.teleop import UserInput
from services.bus import zenoh_config
from services.owners import Owners
from services.ports import reserve_ports
from services.registry import SESSION_SERVICES
from services.supervisor import Supervisor
from tests.services.conftest import Inbox, until

USERS = [f"user-{i}" for i in range(40)]


def test_every_instance_names_the_same_owner_a_claim_holds_and_a_gone_ones_users_pass_on():
    with reserve_ports(1) as lease:
        (endpoint,) = lease.endpoints()
        with (
            zenoh.open(zenoh_config(listen=[endpoint])) as one,
            zenoh.open(zenoh_config(connect=[endpoint])) as two,
        ):
            alive_one = one.liveliness().declare_token(keys.alive_key("assist", "host-1"))
            alive_two = two.liveliness().declare_token(keys.alive_key("assist", "host-2"))
            gone: list[str] = []
            first = Owners(one, "assist", "host-1", gone.append)
            second = Owners(two, "assist", "host-2", gone.append)
            try:
                assert until(lambda: len(first.instances) == len(second.instances) == 2)
                assert [first.owner_of(u) for u in USERS] == [second.owner_of(u) for u in USERS]
                assert 5 < sum(first.mine(u) for u in USERS) < 35  # the users are shared
                theirs = next(u for u in USERS if second.mine(u))
                first.claim(theirs)  # a claim outranks the hash, in both views
                assert first.mine(theirs)
                assert until(lambda: second.owner_of(theirs) == "host-1")
                first.release(theirs)
                assert until(lambda: second.mine(theirs))
                first.claim(theirs)
                assert until(lambda: not second.mine(theirs))
                alive_one.undeclare()  # host-1 goes: its users, its claimed one too, pass on
                assert until(lambda: gone == ["host-1"])
                assert all(second.mine(u) for u in USERS)
            finally:
                first.close()
                second.close()
                alive_two.undeclare()


@pytest.mark.slow
def test_a_killed_assist_services_sessions_go_on_with_another():
    with Supervisor.on_free_ports(SESSION_SERVICES) as services:
        services.wait_ready()
        with Supervisor.on_free_ports(("assist",), connect=services.client_endpoints()) as more:
            endpoints = dict.fromkeys(services.client_endpoints() + more.client_endpoints())
            with zenoh.open(zenoh_config(connect=list(endpoints))) as zsession:
                wait_for_services(zsession, timeout=30.0)

                def both_see_both() -> bool:
                    stats = every_instance_stats(zsession, "assist")
                    return len(stats) == 2 and all(len(s["instances"]) == 2 for s in stats)

                assert until(both_see_both, 30.0)
                clients = [
                    SessionClient.start(zsession, f"shared-{i}", SessionOptions(clock="real"))
                    for i in range(6)
                ]
                try:
                    _check_handover(zsession, clients)
                finally:
                    for client in clients:
                        client.close()


def _check_handover(zsession: zenoh.Session, clients: list[SessionClient]) -> None:
    names = {f"{c.user}/{c.session}": c for c in clients}
    held = {s["instance"]: set(s["sessions"]) for s in every_instance_stats(zsession, "assist")}
    assert sorted(n for sessions in held.values() for n in sessions) == sorted(names)
    victim = max(held, key=lambda instance: len(held[instance]))
    survivor = next(instance for instance in held if instance != victim)
    taken = [names[n] for n in held[victim]]
    beliefs = Inbox(zsession, taken[0].keys["belief"])
    stop = threading.Event()

    def steer() -> None:
        timer = threading.Event()
        while not stop.is_set():
            for client in clients:
                client.send(UserInput(np.array([0.01, 0.0, 0.0]), np.zeros(3)))
            timer.wait(0.01)

    steering = threading.Thread(target=steer)
    steering.start()
    try:
        os.kill(int(victim.rpartition("-")[2]), signal.SIGKILL)

        def taken_over() -> bool:
            stats = {s["instance"]: s for s in every_instance_stats(zsession, "assist")}
            return survivor in stats and held[victim] <= set(stats[survivor]["sessions"])

        # past Zenoh's 10 s lease: where the killed process's socket is not seen closing (a
        # busy host), its liveliness token goes only when the lease runs out
        assert until(taken_over, 30.0)
        before = {c: robot_stats(zsession, c.user, c.session)["commands"] for c in taken}
        assert until(
            lambda: all(
                robot_stats(zsession, c.user, c.session)["commands"] > before[c] for c in taken
            )
        )
        beliefs.items.clear()
        assert beliefs.wait(lambda item: b'"assisting"' in item)  # assisted again
    finally:
        stop.set()
        steering.join()
        beliefs.close()
    for client in clients:  # each session ends with its owner, the new one too
        client.end()


class _RobotLate:
    """A robot that has yet to see a gone instance go: it refuses the adoption `refusals`
    times (as services/robot.py does while the old owner is alive to it), then opens it."""

    def __init__(self, refusals: int, code: str = "out_of_range"):
        self.refusals, self.code, self.asked = refusals, code, 0

    def adopt(self, user: str, session: str) -> dict:
        self.asked += 1
        if self.asked <= self.refusals:
            raise ProtocolError(self.code, f"robot: session {user}/{session} is open for another")
        return {"state": {"episode": 0}}


def test_a_takeover_waits_for_the_robot_to_see_the_old_owner_go(monkeypatch):
    """The instance that takes a gone one's sessions over may see it go before the robot
    does (CI saw it: the session was refused once and lost for good). It asks again until
    the robot lets the world go; any other refusal, and one past the wait, still raises."""
    from types import SimpleNamespace

    from services import assist
    from services.assist import AssistService

    monkeypatch.setattr(assist, "ADOPT_WAIT_S", 0.5)
    late = _RobotLate(refusals=3)
    service = SimpleNamespace(robot=late, closing=False)
    assert AssistService._adopted_world(service, "ann", "s1") == {"state": {"episode": 0}}
    assert late.asked == 4
    for robot in (_RobotLate(1, code="unknown_session"), _RobotLate(10**9)):
        service = SimpleNamespace(robot=robot, closing=False)
        with pytest.raises(ProtocolError):
            AssistService._adopted_world(service, "ann", "s1")
    assert robot.asked >= 0.5 / assist.ADOPT_RETRY_S / 2  # it kept asking for the wait
