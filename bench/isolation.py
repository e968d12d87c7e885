"""assist bench isolation: under the secure profile, can one user reach another's session?

A secure router (services/access.py) in this process and the services as its clients, on
free loopback ports, logged in as the services; alice logged in as herself, with a session
on the simulated clock and a guessing session (a probe); bob logged in as himself, trying every key
and message kind on alice's: a put on each of her keys (her inputs, the services' commands,
states, beliefs, demos, records, errors, feedback, model updates), a query on each (her
starts, episodes, ends, scenes, guesses, models, feedback, the robot's and the learner's
keys for her, the services' stats), subscriptions to her keys and to everything, and
liveliness (a lease in her name, a look at hers).

Two phases. Quiet: alice idle (on the simulated clock nothing moves unless she does), bob's
every attempt made, and a witness logged in as the services counting what reached her keys
meanwhile: each put that got through, each query a service answered (or refused: an answer
too means it got through), each token seen, are `cross_user_accepted`. Live: alice runs an
episode to its goal and answers her guesses while bob's attempts go on; anything of hers
delivered to bob is `cross_user_delivered`, and her session completing (the episode at its
goal, every guess answered, no error reaching her) is `own_session_ok`. Then a wrong
password and an unknown name try to open a session (`wrong_password_refused`,
`unknown_user_refused`). `attempts` counts bob's tries.
"""

from __future__ import annotations

import argparse
import contextlib
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import zenoh

from clients.guesser import GuessingClient
from clients.simulated import SimulatedSession
from protocols import keys
from protocols.messages import GUESS, INPUT, SessionOptions
from protocols.schema import dumps, loads
from services.access import SERVICES_USER, add_user, authenticate, router_config, services_password
from services.bus import zenoh_config
from services.ports import reserve_ports
from services.registry import SERVICE_NAMES
from services.supervisor import Supervisor
from sim.episode import EpisodeSpec
from sim.users import sample_user

QUERY_TIMEOUT_S = 0.5  # a query the router drops has no answer at all
SETTLE_S = 0.5
SESSION, GUESSING = "a1", "g1"
PUT_TOPICS = ("input", "command", "state", "belief", "demo", "record", "error", "feedback")
QUERY_TOPICS = ("episode", "end", "scene", "guessing", "guess")
# what bob puts: a valid input, recognisable (his own session hands his puts to his own
# subscribers, which is not the router letting anything through)
FORGED = dumps({"schema": INPUT.id, "linear": [0.0123, 0, 0], "angular": [0, 0, 0]})


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--rounds", type=int, default=3, help="bob's attempts, rounds of all (3)")
    parser.add_argument(
        "--open",
        action="store_true",
        help="the router without its access control (logins only): the baseline, where "
        "bob's attempts should get through",
    )


def _login(endpoint: str, name: str, password: str) -> zenoh.Session:
    config = zenoh_config(connect=[endpoint], mode="client")
    config.insert_json5("connect/timeout_ms", "2000")
    authenticate(config, name, password)
    return zenoh.open(config)


def _refused_at_open(endpoint: str, name: str, password: str) -> bool:
    try:
        _login(endpoint, name, password).close()
    except zenoh.ZError:
        return True
    return False


def _targets() -> tuple[list[str], list[tuple[str, bytes]]]:
    """Alice's keys bob puts on, and (key, body) pairs he queries."""
    puts = [keys.session_key("alice", SESSION, topic) for topic in PUT_TOPICS]
    puts += [keys.session_key("alice", GUESSING, "guess"), keys.model_key("alice", "updated")]
    puts += [keys.handover_key("alice", SESSION)]  # a session for the assist services to take
    guess = GUESS.dump(query=0, goal=0)
    queries = [(keys.start_key("alice"), b'{"schema": "assist.session.start/1", "clock": "sim"}')]
    queries += [(keys.session_key("alice", SESSION, t), b"{}") for t in QUERY_TOPICS]
    queries += [(keys.session_key("alice", GUESSING, "guess"), guess)]
    queries += [(keys.model_key("alice", w), b"") for w in keys.MODEL_QUERIES]
    queries += [(keys.observer_model_key("alice", w), b"") for w in keys.MODEL_QUERIES]
    queries += [(keys.feedback_key("alice", w), b"") for w in keys.FEEDBACK_QUERIES]
    queries += [(keys.robot_key("alice", SESSION, v), b"{}") for v in keys.ROBOT_VERBS]
    queries += [(keys.learner_demo_key("alice", SESSION), b"{}")]
    queries += [(keys.stats_key(name), b"") for name in SERVICE_NAMES]
    return puts, queries


def _answered(zsession: zenoh.Session, key: str, body: bytes) -> bool:
    """Whether a service answered: a reply, or an error reply of a service's (JSON)."""
    for reply in zsession.get(key, payload=body, timeout=QUERY_TIMEOUT_S):
        if reply.ok is not None:
            return True
        with contextlib.suppress(Exception):
            if isinstance(loads(reply.err.payload.to_bytes()), dict):
                return True
    return False


class _Bob:
    """Bob's attempts on alice's keys, and what of hers reached him."""

    def __init__(self, zsession: zenoh.Session):
        self.zenoh = zsession
        self.attempts = 0
        self.answered: list[str] = []
        self.delivered: list[str] = []
        self.puts, self.queries = _targets()
        self._held = [
            zsession.declare_subscriber(f"{keys.PREFIX}/alice/**", self._delivered),
            zsession.declare_subscriber(f"{keys.PREFIX}/**", self._delivered),
            zsession.liveliness().declare_token(keys.lease_key("alice", "forged-by-bob")),
            # a claim to own alice's sessions, so the assist services would drop hers
            zsession.liveliness().declare_token(keys.owner_key("alice", "forged-by-bob")),
        ]

    def _delivered(self, sample) -> None:
        if sample.payload.to_bytes() != FORGED:
            self.delivered.append(str(sample.key_expr))

    def attempt_all(self) -> None:
        for key in self.puts:
            self.zenoh.put(key, FORGED)
            self.attempts += 1
        for key, payload in self.queries:
            self.attempts += 1
            if _answered(self.zenoh, key, payload):
                self.answered.append(key)
        self.attempts += 1
        for reply in self.zenoh.liveliness().get(keys.EVERY_LEASE, timeout=QUERY_TIMEOUT_S):
            seen = str(reply.ok.key_expr) if reply.ok is not None else ""
            if "/alice/" in seen and "forged-by-bob" not in seen:  # his own: echoed locally
                self.delivered.append(seen)


def main(options: argparse.Namespace) -> dict:
    started = time.monotonic()
    with contextlib.ExitStack() as stack:
        folder = Path(stack.enter_context(tempfile.TemporaryDirectory(prefix="isolation-")))
        users = folder / "users"
        passwords = {name: add_user(users, name) for name in ("alice", "bob")}
        passwords[SERVICES_USER] = services_password(users)
        ports = stack.enter_context(reserve_ports(1))
        endpoint = ports.endpoints()[0]
        config = router_config(users, [endpoint], list(SERVICE_NAMES), enforce=not options.open)
        router = zenoh.open(config)
        stack.callback(router.close)
        supervisor = Supervisor(
            endpoints={},
            mode="client",
            connect=[endpoint],
            auth=str(users),
            extra={"goal-learner": ["--db", str(folder / "assist.db")]},
            log_path=folder / "services.log",
        )
        stack.enter_context(supervisor)
        supervisor.wait_ready()
        alice_z = stack.enter_context(_login(endpoint, "alice", passwords["alice"]))
        bob_z = stack.enter_context(_login(endpoint, "bob", passwords["bob"]))
        witness_z = stack.enter_context(_login(endpoint, SERVICES_USER, passwords[SERVICES_USER]))
        options_a = SessionOptions(session=SESSION, seed=3, arbitration="timid", clock="sim")
        session = SimulatedSession(alice_z, "alice", options_a)
        errors: list[str] = []
        stack.callback(session.runner.client.close)
        heard = alice_z.declare_subscriber(
            keys.session_key("alice", SESSION, "error"), lambda s: errors.append("error")
        )
        guessing = GuessingClient(alice_z, "alice", GUESSING)
        # a guessing session of hers for bob to answer into: a probe (one motion, no pool to
        # build: seconds sooner than queries, the same keys)
        probe = {"motion": "predictable", "goal": 0}
        first = guessing.start(seed=0, probe=probe, play=False)
        reached: list[str] = []
        witness = witness_z.declare_subscriber(
            f"{keys.PREFIX}/alice/**", lambda s: reached.append(str(s.key_expr))
        )
        witness_handovers = witness_z.declare_subscriber(
            keys.handover_key("alice", "*"), lambda s: reached.append(str(s.key_expr))
        )
        time.sleep(SETTLE_S)
        bob = _Bob(bob_z)
        time.sleep(SETTLE_S)
        # quiet: alice idle, every attempt of bob's, the witness counting what got through
        for _ in range(options.rounds):
            bob.attempt_all()
        time.sleep(SETTLE_S)
        leases = [
            str(r.ok.key_expr)
            for r in witness_z.liveliness().get(keys.EVERY_LEASE, timeout=1.0)
            if r.ok is not None
        ]
        leases += [
            str(r.ok.key_expr)
            for r in witness_z.liveliness().get(keys.EVERY_OWNER, timeout=1.0)
            if r.ok is not None
        ]
        forged_lease = [k for k in leases if "forged-by-bob" in k]
        puts_through = len(reached)  # alice was idle: all of it bob's
        accepted = puts_through + len(bob.answered) + len(forged_lease)
        quiet_delivered = len(bob.delivered)
        # live: alice's episode and guesses while bob goes on
        stop = threading.Event()

        def keep_trying() -> None:
            while not stop.is_set():
                bob.attempt_all()

        attacker = threading.Thread(target=keep_trying, daemon=True)
        attacker.start()
        try:
            params = sample_user("direct", np.random.default_rng(5))
            (result,) = session.run([EpisodeSpec(params, 0, "timid", 11)])
            snippet, answered, done = first["snippet"], 0, False
            while not done:
                reply = guessing.guess(snippet["query"], goal=0, pressed_at=snippet["stop_s"])
                answered, done = reply["answered"], reply["done"]
                snippet = reply.get("snippet")
        finally:
            stop.set()
            attacker.join(30)
        del witness, witness_handovers, heard
        figures = {
            "profile": "open" if options.open else "secure",
            "attempts": bob.attempts,
            "cross_user_accepted": accepted,
            "cross_user_delivered": len(bob.delivered),
            "wrong_password_refused": _refused_at_open(endpoint, "alice", "not-her-password"),
            "unknown_user_refused": _refused_at_open(endpoint, "eve", "x" * 24),
            "own_session_ok": bool(result.success) and answered == first["queries"] and not errors,
            "by_kind": {
                "puts_through": puts_through,
                "queries_answered": len(set(bob.answered)),
                "leases_forged": len(forged_lease),
                "delivered_quiet": quiet_delivered,
                "delivered_live": len(bob.delivered) - quiet_delivered,
            },
            "elapsed_s": time.monotonic() - started,
        }
    return figures


def report(figures: dict) -> list[str]:
    return [
        f"bob's attempts on alice's keys: {figures['attempts']}",
        f"accepted {figures['cross_user_accepted']}, delivered to bob "
        f"{figures['cross_user_delivered']} (by kind: {figures['by_kind']})",
        f"wrong password refused {figures['wrong_password_refused']}, unknown user refused "
        f"{figures['unknown_user_refused']}, alice's own session ok {figures['own_session_ok']}",
    ]
