"""What every service shares: a refused query is answered without keeping its payload, and
no session where clients log in maps another process's shared memory."""

from __future__ import annotations

import gc
import json

import zenoh

from protocols import keys
from protocols.schema import loads
from services.bus import zenoh_config
from services.robot import RobotService


def _frames_in_garbage(name: str) -> int:
    """Frames of the function `name` among what the collector finds unreachable now."""
    gc.collect()
    gc.set_debug(gc.DEBUG_SAVEALL)
    try:
        gc.collect()
        return sum(
            1 for item in gc.garbage if hasattr(item, "f_code") and item.f_code.co_name == name
        )
    finally:
        gc.set_debug(0)
        gc.garbage.clear()


def test_a_refused_robot_query_leaves_no_cycle_holding_its_megabyte():
    """A refusal once went through a handler raising the caught error again: the error, its
    traceback and the callback's frame (the payload, the query) made a cycle, and the robot
    kept 15 MB per 1,000 hostile megabyte queries."""
    body = json.dumps({"schema": "assist.robot.open/1", "session": "x" * 1_000_000}).encode()
    with RobotService(zenoh_config()) as robot:
        gc.disable()
        try:
            for verb in ("open", "reset", "stats"):
                replies = list(
                    robot.zenoh.get(keys.robot_key("u", "s", verb), payload=body, timeout=5.0)
                )
                assert len(replies) == 1 and replies[0].ok is None
                code = loads(replies[0].err.payload.to_bytes())["code"]
                assert code in ("out_of_range", "wrong_schema"), (verb, code)
            assert _frames_in_garbage("_on_control") == 0
        finally:
            gc.enable()


def test_a_logged_in_session_uses_no_shared_memory_and_a_local_default_one_does(tmp_path):
    """Where clients log in, a local sender's shared-memory pool would be mapped into the
    receiving service (+22 MB each), and the sender could go on writing what the service
    reads; on one trusted machine it stays on (Zenoh's default: states pass 3 KiB)."""
    from services.access import add_user, services_password

    assert zenoh_config().get_json("transport/shared_memory/enabled") == "true"
    users = tmp_path / "users"
    add_user(users, "alice")
    services_password(users)
    secure = zenoh_config(mode="client", auth=str(users))
    assert secure.get_json("transport/shared_memory/enabled") == "false"


def test_the_deploy_files_and_the_secure_router_turn_shared_memory_off(tmp_path):
    from pathlib import Path

    from services.access import add_user, router_config

    deploy = Path(__file__).resolve().parents[2] / "deploy"
    for path in sorted(deploy.glob("*.json5")):
        config = zenoh.Config.from_file(str(path))
        assert config.get_json("transport/shared_memory/enabled") == "false", path.name
    add_user(tmp_path / "users", "alice")
    config = router_config(tmp_path / "users", ["tcp/127.0.0.1:0"], ["robot"])
    assert config.get_json("transport/shared_memory/enabled") == "false"
