"""The secure profile's access control: the ACL made from a users file, and a real Zenoh
router enforcing it. A client authenticated as bob tries alice's keys (put, query,
subscribe, liveliness) and gets nothing through; alice's own traffic flows; a wrong
password and an unknown user are refused when the session opens."""

from __future__ import annotations

import json
import stat
import threading
import time

import pytest
import zenoh

from protocols import keys
from services.access import (
    SERVICES_USER,
    UsersFileError,
    access_control,
    add_user,
    authenticate,
    read_users,
    remove_user,
    router_config,
    services_password,
    set_password,
)
from services.ports import loopback_endpoint
from services.registry import SERVICE_NAMES
from tests.services.conftest import until


def test_the_users_file_is_private_and_each_change_is_kept(tmp_path):
    path = tmp_path / "conf" / "users"
    alice = add_user(path, "alice")
    assert len(alice) >= 24 and stat.S_IMODE(path.stat().st_mode) == 0o600
    add_user(path, "bob", "a long password 1")
    with pytest.raises(UsersFileError, match="a user already"):
        add_user(path, "bob")
    with pytest.raises(UsersFileError, match="12 characters"):
        add_user(path, "carol", "short")
    rotated = set_password(path, "alice")
    assert rotated != alice and read_users(path)["alice"] == rotated
    remove_user(path, "bob")
    assert list(read_users(path)) == ["alice"]
    with pytest.raises(UsersFileError, match="no user"):
        remove_user(path, "bob")
    services = services_password(path)
    assert services_password(path) == services  # made once, then kept
    with pytest.raises(UsersFileError, match="an identity of the system's own"):
        remove_user(path, SERVICES_USER)
    assert stat.S_IMODE(path.stat().st_mode) == 0o600


def test_each_users_rules_name_only_their_own_keys():
    acl = access_control(["alice", "bob", SERVICES_USER], list(SERVICE_NAMES))
    assert acl["default_permission"] == "deny"
    by_id = {rule["id"]: rule for rule in acl["rules"]}
    alice = [r for rid, r in by_id.items() if rid.startswith("alice.")]
    assert alice and all(
        "/bob/" not in k and "/@robot/" not in k and "/@learner/" not in k
        for rule in alice
        for k in rule["key_exprs"]
    )
    own = {k for rule in alice for k in rule["key_exprs"]}
    assert keys.start_key("alice") in own and keys.session_key("alice", "*", "input") in own
    assert keys.session_key("alice", "*", "command") not in own  # the robot's, not hers
    assert keys.session_key("alice", "*", "state") in by_id["alice.deliver"]["key_exprs"]
    assert keys.session_key("alice", "*", "state") not in by_id["alice.put"]["key_exprs"]
    assert keys.stats_key("assist") not in own
    subjects = {s["id"]: s["usernames"] for s in acl["subjects"]}
    assert subjects == {"alice": ["alice"], "bob": ["bob"], "services": [SERVICES_USER]}


def _client(endpoint: str, name: str, password: str) -> zenoh.Session:
    config = zenoh.Config()
    config.insert_json5("mode", '"client"')
    config.insert_json5("connect/endpoints", json.dumps([endpoint]))
    config.insert_json5("scouting/multicast/enabled", "false")
    config.insert_json5("connect/timeout_ms", "2000")
    authenticate(config, name, password)
    return zenoh.open(config)


@pytest.fixture
def secured(tmp_path):
    """A router enforcing the users file's ACL, a stand-in service authenticated as the
    services (it answers starts, takes inputs, publishes states) and alice's and bob's
    clients."""
    path = tmp_path / "users"
    passwords = {name: add_user(path, name) for name in ("alice", "bob")}
    passwords[SERVICES_USER] = services_password(path)
    with loopback_endpoint() as endpoint:
        router = zenoh.open(router_config(path, [endpoint], list(SERVICE_NAMES)))
        sessions = {n: _client(endpoint, n, p) for n, p in passwords.items()}
        service = sessions[SERVICES_USER]
        inputs: list[str] = []
        lock = threading.Lock()

        def take(sample) -> None:
            with lock:
                inputs.append(str(sample.key_expr))

        held = [
            service.declare_subscriber(keys.every_session("input"), take),
            service.declare_queryable(keys.START_ALL, lambda q: q.reply(q.key_expr, b"{}")),
            service.liveliness().declare_token(keys.alive_key("assist", "i1")),
        ]
        yield {"endpoint": endpoint, "passwords": passwords, "inputs": inputs, **sessions}
        del held
        for session in sessions.values():
            session.close()
        router.close()


def _replies(session: zenoh.Session, key: str) -> list[bytes]:
    return [r.ok.payload.to_bytes() for r in session.get(key, timeout=1.5) if r.ok is not None]


GRACE_S = 0.3  # after what alice got, as long again for bob's copy, were it let through


def test_bob_reaches_nothing_of_alices_and_alice_reaches_her_own(secured):
    alice, bob, service = secured["alice"], secured["bob"], secured[SERVICES_USER]
    assert until(lambda: _replies(alice, keys.start_key("alice")) == [b"{}"])
    assert _replies(bob, keys.start_key("alice")) == []
    assert _replies(bob, keys.start_key("bob")) == [b"{}"]
    own = [keys.session_key(u, "s1", "input") for u in ("alice", "bob")]

    def send() -> bool:
        alice.put(own[0], b"{}")
        bob.put(keys.session_key("alice", "s1", "input"), b"{}")  # forged: dropped at the router
        bob.put(keys.session_key("alice", "s1", "command"), b"{}")  # not even his own to send
        bob.put(own[1], b"{}")
        return set(own) <= set(secured["inputs"])

    assert until(send)
    assert set(secured["inputs"]) == set(own)  # only the two users' own inputs came through
    seen: dict[str, list[str]] = {"alice": [], "bob": []}
    subscribers = [
        alice.declare_subscriber(
            keys.every_session("state", "alice"), lambda s: seen["alice"].append(1)
        ),
        bob.declare_subscriber(
            keys.every_session("state", "alice"), lambda s: seen["bob"].append(1)
        ),
        bob.declare_subscriber(f"{keys.PREFIX}/**", lambda s: seen["bob"].append(str(s.key_expr))),
    ]

    def publish() -> bool:
        service.put(keys.session_key("alice", "s1", "state"), b"{}")
        service.put(keys.session_key("alice", "s1", "belief"), b"{}")
        return bool(seen["alice"])

    assert until(publish)
    time.sleep(GRACE_S)
    assert seen["alice"] and seen["bob"] == []
    # liveliness: bob may not hold alice's lease, and sees the services' tokens, not hers
    tokens = [
        alice.liveliness().declare_token(keys.lease_key("alice", "s1")),
        bob.liveliness().declare_token(keys.lease_key("alice", "s2")),
    ]

    def leases() -> list[str]:
        replies = service.liveliness().get(keys.EVERY_LEASE, timeout=1.0)
        return [str(r.ok.key_expr) for r in replies if r.ok is not None]

    assert until(lambda: bool(leases()))
    time.sleep(GRACE_S)
    assert leases() == [keys.lease_key("alice", "s1")]

    def alive() -> list[str]:
        replies = bob.liveliness().get(keys.every_alive(), timeout=1.0)
        return [str(r.ok.key_expr) for r in replies if r.ok is not None]

    assert until(lambda: alive() == [keys.alive_key("assist", "i1")])
    his_view = [str(r.ok.key_expr) for r in bob.liveliness().get(keys.EVERY_LEASE, timeout=1.0)]
    assert keys.lease_key("alice", "s1") not in his_view  # (his own token is his session's)
    del subscribers, tokens


@pytest.mark.parametrize("name, password", [("alice", "not her password"), ("eve", "x" * 20)])
def test_a_wrong_password_or_an_unknown_user_is_refused_at_open(secured, name, password):
    with pytest.raises(zenoh.ZError):
        _client(secured["endpoint"], name, password)


@pytest.mark.slow
def test_assist_up_secure_serves_a_users_own_session_and_nothing_of_it_to_another(tmp_path):
    """The whole profile: a secure router, the services its clients logged in as the
    services; alice's session through it with her own login, bob refused on her keys."""
    import os
    import signal
    import subprocess
    import sys
    from pathlib import Path

    from clients.session import SessionClient
    from protocols.messages import SessionOptions
    from protocols.schema import ProtocolError
    from services.access import write_users
    from services.bus import zenoh_config

    users = tmp_path / "users"
    logins = {}
    for name in ("alice", "bob"):
        password = add_user(users, name)
        logins[name] = tmp_path / f"{name}.login"
        write_users(logins[name], {name: password})
    root = Path(__file__).resolve().parents[2]
    with loopback_endpoint() as endpoint:
        proc = subprocess.Popen(
            [
                *(sys.executable, "-m", "cli", "up", "--secure", "--users-file", str(users)),
                *("-l", endpoint, "--db", str(tmp_path / "assist.db")),
            ],
            stdout=subprocess.PIPE,
            stderr=subprocess.DEVNULL,
            text=True,
            cwd=root,
            start_new_session=True,
        )
        try:
            lines = []
            for line in proc.stdout:
                lines.append(line)
                if line.startswith("ready"):
                    break
            else:
                raise AssertionError(f"assist up --secure ended early: {lines}")
            assert lines[0].startswith("router listening") and "secure" in lines[0]

            def login(name: str):
                config = zenoh_config(connect=[endpoint], mode="client", auth=str(logins[name]))
                return zenoh.open(config)

            with login("alice") as alice_z, login("bob") as bob_z:
                options = SessionOptions(seed=2, clock="sim", session="s1")
                alice = SessionClient.start(alice_z, "alice", options)
                assert alice.started["scene"]["objects"]
                alice.end()
                with pytest.raises(ProtocolError) as info:  # no service answers him there
                    SessionClient.start(bob_z, "alice", SessionOptions(clock="sim"))
                assert info.value.code == "unavailable"
                bob = SessionClient.start(bob_z, "bob", SessionOptions(clock="sim"))
                bob.end()
            os.killpg(proc.pid, signal.SIGINT)
            assert proc.wait(timeout=10) == 0
        finally:
            if proc.poll() is None:
                os.killpg(proc.pid, signal.SIGKILL)


def test_assist_users_manages_the_file_and_says_what_is_wrong(tmp_path):
    import subprocess
    import sys

    path = tmp_path / "users"

    def users(*args: str, stdin: str = "") -> subprocess.CompletedProcess:
        command = [sys.executable, "-m", "cli", "users", "--file", str(path), *args]
        return subprocess.run(command, capture_output=True, text=True, input=stdin, timeout=60)

    added = users("add", "alice")
    assert added.returncode == 0 and read_users(path)["alice"] in added.stdout
    given = users("add", "bob", "--password-stdin", stdin="correct horse battery\n")
    assert given.returncode == 0 and "correct horse" not in given.stdout
    assert read_users(path)["bob"] == "correct horse battery"
    assert users("list").stdout.split() == ["alice", "bob"]
    again = users("add", "alice")
    assert again.returncode == 2 and "a user already" in again.stderr
    bad = users("add", "../x")
    assert bad.returncode == 2 and "must be 1-64" in bad.stderr
    before = read_users(path)["alice"]
    assert users("passwd", "alice").returncode == 0 and read_users(path)["alice"] != before
    assert users("remove", "bob").returncode == 0 and list(read_users(path)) == ["alice"]
    assert users("remove", "bob").returncode == 2


def test_tls_between_a_secure_router_and_clients_with_the_certificates_assist_certs_makes(
    tmp_path,
):
    """`assist certs` makes the lab's CA and the router's certificate; the secure router
    listens on tls/, a client that trusts the lab's CA logs in and talks, one that does not
    is refused; the private keys are the owner's only."""
    import subprocess
    import sys

    from services.bus import zenoh_config
    from services.certs import tls_link

    tls = tmp_path / "tls"
    made = subprocess.run(
        [
            *(sys.executable, "-m", "cli", "certs", "--dir", str(tls)),
            *("--host", "localhost", "--host", "127.0.0.1", "--pages", "127.0.0.1"),
        ],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert made.returncode == 0, made.stderr
    assert "made the lab's CA" in made.stdout
    for key in ("ca.key", "router.key", "pages.key"):
        assert stat.S_IMODE((tls / key).stat().st_mode) == 0o600
    assert "pages certificate for 127.0.0.1" in made.stdout
    users = tmp_path / "users"
    passwords = {"alice": add_user(users, "alice"), SERVICES_USER: services_password(users)}
    with loopback_endpoint() as endpoint:
        secure = endpoint.replace("tcp/127.0.0.1", "tls/localhost")
        router = zenoh.open(router_config(users, [secure], list(SERVICE_NAMES), tls=tls))
        try:

            def client(trusting: bool, name: str = "alice") -> zenoh.Session:
                config = zenoh_config(connect=[secure], mode="client")
                if trusting:
                    link = tls_link(tls, router=False)
                    config.insert_json5("transport/link/tls", json.dumps(link))
                config.insert_json5("connect/timeout_ms", "2000")
                authenticate(config, name, passwords[name])
                return zenoh.open(config)

            with client(True, SERVICES_USER) as service_side, client(True) as alice:
                # a stand-in for the services answering alice's starts, over TLS
                answers = service_side.declare_queryable(
                    keys.start_key("alice"), lambda q: q.reply(q.key_expr, b"{}")
                )
                assert until(lambda: _replies(alice, keys.start_key("alice")) == [b"{}"])
                del answers
            with pytest.raises(zenoh.ZError):
                client(False)  # the lab's CA unknown to it: the router is not trusted
        finally:
            router.close()


def test_the_deploy_files_for_tls_are_zenoh_configs():
    from pathlib import Path

    deploy = Path(__file__).resolve().parents[2] / "deploy"
    config = zenoh.Config.from_file(str(deploy / "service-client-tls.json5"))
    assert json.loads(config.get_json("connect/endpoints"))[0].startswith("tls/")
    assert "ca.pem" in config.get_json("transport/link/tls/root_ca_certificate")


def test_a_rotated_password_counts_from_the_routers_next_start(tmp_path):
    users = tmp_path / "users"
    old = add_user(users, "alice")
    services_password(users)
    with loopback_endpoint() as endpoint:
        router = zenoh.open(router_config(users, [endpoint], list(SERVICE_NAMES)))
        _client(endpoint, "alice", old).close()
        new = set_password(users, "alice")
        _client(endpoint, "alice", old).close()  # the running router read the file at start
        router.close()
        router = zenoh.open(router_config(users, [endpoint], list(SERVICE_NAMES)))
        try:
            with pytest.raises(zenoh.ZError):
                _client(endpoint, "alice", old)
            _client(endpoint, "alice", new).close()
        finally:
            router.close()


def test_a_page_login_is_checked_by_the_users_file_whatever_is_typed(tmp_path):
    from services.access import PAGES_USER, check_login

    users = tmp_path / "users"
    password = add_user(users, "alice")
    pages = services_password(users, PAGES_USER)
    assert check_login(users, "alice", password)
    for name, typed in (("alice", "wrong"), ("alice", "é\u202e" * 3), ("alice", ""), ("eve", "é")):
        assert not check_login(users, name, typed)
    assert not check_login(users, PAGES_USER, pages)  # the system's own never log in on a page


def test_pages_over_https_without_their_certificate_are_refused_before_anything_starts(tmp_path):
    import subprocess
    import sys

    refused = subprocess.run(
        [sys.executable, "-m", "cli", "ui", "--port", "0", "--https", str(tmp_path)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert refused.returncode == 2
    assert "no pages certificate (assist certs --pages HOST)" in refused.stderr
