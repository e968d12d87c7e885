"""assist bench fuzz: hostile messages on every key that takes input, while another user's
clean session goes on.

The four services run as processes on free loopback ports with a store of their own. A clean
user ("clean") drives a session on the simulated clock in lockstep: each input answered with
the next tick's state, its round trip timed `before` the storm, `during` it and `after` it.
Meanwhile the fuzzer, a client of its own, sends `--messages` hostile messages over every
input key of the key space (protocols/keys.py): session starts, inputs, commands, states,
records, episodes, ends, scenes, guessing starts and guesses, models and feedback, the robot's
and the learner's own keys, the services' stats, leases. Each is one of the classes in
`CLASSES`: invalid JSON, wrong types, NaN/Inf/1e999, 1 MB strings, deep nesting, empty and
binary payloads, other users' and unknown sessions, path-like and unicode names (`../x`,
`*`, `@x`, right-to-left marks: in a body, as names a key cannot hold, or as the key's own
chunks where Zenoh takes them), and a burst of `--burst-rate` messages a second for
`--burst-s` on one user's keys. A tenth of the rest goes to the pages' server (`assist ui`,
a child of its own) as websocket frames over 8 pages at once: hellos of odd roles and
names, requests before a hello, hostile wire bodies, experimenters' requests from
participants' pages, binary frames (the server closes the page; it opens again), unclosed
braces and frames past the 64 KiB limit; `pages` counts them, what was answered, and
whether the server still answers after. Queries are answered or not: every query to a key a
service answers must get an answer, an error one counted in `reply_err`; none in
QUERY_TIMEOUT_S is a hang.

Figures: `messages` (by class in `by_class`), `crashes` (service processes that exited),
`hangs`, `store_changes` (rows added, removed or changed in the store, but the clean user's
own: its session's, and the model versions its demos make), `unknown_error_codes` (codes
of error replies that docs/protocol.md does not list),
`rss_growth_mb` (the services' resident memory after the storm minus before, the clean
session live at both: its episode's recording grows ~0.3 KB a tick meanwhile), `refused` (the
services' refusal counters, summed), `reply_err`, and the clean session's round trip
`before.p99_ms`, `during.p99_ms` (during the burst, as the issue has it), `after.p99_ms`
with `during_ratio` and `after_ratio`, and `storm.p99_ms` with `storm_ratio` over the whole
storm (the burst and everything after it), `burst_rate` the burst's measured rate.
"""

from __future__ import annotations

import argparse
import contextlib
import functools
import itertools
import multiprocessing
import os
import sqlite3
import tempfile
import threading
import time
from collections import Counter
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import zenoh

from bench.common import percentiles, service_stats
from bench.cpu import cpu_seconds
from cli.args import integer, number
from clients.session import SessionClient
from protocols import keys
from protocols.messages import STATE, SessionOptions
from protocols.schema import ERROR_CODES, loads
from protocols.teleop import UserInput
from services.bus import zenoh_config
from services.node import resident_mb
from services.registry import SERVICE_NAMES
from services.supervisor import Supervisor

QUERY_TIMEOUT_S = 5.0  # a service answers every query it takes, refusals too
CLEAN, CLEAN_SESSION = "clean", "c1"
TICKS = 500  # the clean session's round trips before and after (a p99 of 150 read one hiccup)
MEGABYTE = "x" * 1_000_000
NAMES = ("../x", "a/b", "*", "**", "@x", "\u202ealice", "a b", "", "é", "x" * 100)
CLASSES = (
    "invalid_json",
    "wrong_types",
    "not_finite",
    "huge_strings",
    "deep_nesting",
    "empty",
    "binary",
    "other_users",
    "unknown_sessions",
    "names",
)
SCHEMAS = (
    "assist.session.start/1",
    "assist.input/1",
    "assist.command/1",
    "assist.state/1",
    "assist.session.record/1",
    "assist.episode.start/1",
    "assist.session.end/1",
    "assist.guessing.start/1",
    "assist.guess/1",
    "assist.demo/1",
    "assist.robot.open/1",
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--messages", type=integer(100), default=100_000, help="hostile messages (100000)"
    )
    parser.add_argument(
        "--burst-rate", type=integer(1), default=2000, help="the burst's messages a second"
    )
    parser.add_argument("--burst-s", type=number(0.0), default=10.0, help="the burst's length (s)")
    parser.add_argument("--seed", type=int, default=0, help="the messages' draws (0)")
    parser.add_argument("--keep", metavar="DIR", help="keep the store and services.log here")


def _payload(kind: str, rng: np.random.Generator) -> bytes:
    """A hostile body of one class."""
    schema = SCHEMAS[int(rng.integers(len(SCHEMAS)))]
    if kind == "invalid_json":
        return [b"{", b'{"schema": ', b"[]", b"null", b'"text"', b"{'a': 1}", b"{}}"][
            int(rng.integers(7))
        ]
    if kind == "wrong_types":
        wrong = [{"linear": "fast"}, {"tick": [1]}, {"seed": "0"}, {"query": None}, {"goal": {}}]
        return _json({"schema": schema, **wrong[int(rng.integers(len(wrong)))]})
    if kind == "not_finite":
        value = [b"NaN", b"Infinity", b"-Infinity", b"1e999"][int(rng.integers(4))]
        return b'{"schema": "%s", "linear": [%s, 0, 0], "seed": %s, "dt": %s}' % (
            schema.encode(),
            value,
            value,
            value,
        )
    if kind == "huge_strings":
        return _huge(schema)
    if kind == "deep_nesting":
        return b"[" * 20_000 + b"]" * 20_000
    if kind == "empty":
        return b""
    if kind == "binary":
        return rng.bytes(int(rng.integers(1, 256)))
    name = NAMES[int(rng.integers(len(NAMES)))]
    return _json({"schema": schema, "session": name, "user": name, "goal": 0, "query": 0})


@functools.cache
def _huge(schema: str) -> bytes:
    """A body of two 1 MB strings: encoded once a schema (encoding 2 MB took 8 ms, and the
    fuzzer's CPU is the host's, which the clean session shares)."""
    return _json({"schema": schema, "session": MEGABYTE, "arbitration": MEGABYTE})


def _json(body: dict) -> bytes:
    import json

    return json.dumps(body).encode()


def _targets(rng: np.random.Generator, kind: str) -> tuple[str, bool]:
    """A key that takes input (and whether it is a query), for a message of `kind`: the
    fuzzer's own users mostly; the clean user's keys for `other_users`, with unknown
    sessions; odd chunks for `names` where Zenoh takes them."""
    user = CLEAN if kind == "other_users" else f"fuzz{int(rng.integers(4))}"
    session = "nosuch" if kind == "unknown_sessions" else f"s{int(rng.integers(3))}"
    if kind == "names":
        user = ["x..", "%2e%2e", "\u202eu", "é", "a-b.c"][int(rng.integers(5))]
    pick = int(rng.integers(15))
    if pick == 14:  # a liveliness token (the assist service watches leases)
        return keys.lease_key(user, session), False
    if pick == 0:
        return keys.START_ALL.replace("*", user), True
    if pick <= 4:
        topic = ("input", "command", "state", "record")[pick - 1]
        return f"{keys.PREFIX}/{user}/{session}/{topic}", False
    if pick <= 9:
        topic = ("episode", "end", "scene", "guessing", "guess")[pick - 5]
        return f"{keys.PREFIX}/{user}/{session}/{topic}", True
    if pick == 10:
        what = ("model/current", "model/history", "model/observer/current", "feedback/history")
        return f"{keys.PREFIX}/{user}/{what[int(rng.integers(4))]}", True
    if pick == 11:
        verb = keys.ROBOT_VERBS[int(rng.integers(len(keys.ROBOT_VERBS)))]
        return f"{keys.PREFIX}/@robot/{user}/{session}/{verb}", True
    if pick == 12:
        return f"{keys.PREFIX}/@learner/{user}/{session}/demo", True
    return keys.stats_key(SERVICE_NAMES[int(rng.integers(len(SERVICE_NAMES)))]), True


class _Fuzzer:
    """The hostile client: its messages, what the services answered and what went unanswered."""

    def __init__(self, zsession: zenoh.Session, seed: int):
        self.zenoh = zsession
        self.seed = seed
        self.rng = np.random.default_rng(seed)  # the burst's and the frames' (one thread)
        self.sent: Counter = Counter()
        self.reply_err = 0
        self.reply_ok = 0
        self.unknown_codes: list[str] = []  # error replies whose code the protocol lacks
        self.hangs: list[str] = []
        self.rejected_locally = 0  # keys Zenoh itself refuses (not a valid key expression)
        self.burst_window = [0.0, 0.0]  # the burst's first and last moment (time.monotonic())
        self._lock = threading.Lock()

    def one(self, job: tuple[int, str]) -> None:
        number, kind = job
        rng = np.random.default_rng([self.seed, number])  # its own: the workers share no state
        key, is_query = _targets(rng, kind)
        body = _payload(kind, rng)
        with self._lock:
            self.sent[kind] += 1
        try:
            if "/@lease/" in key:
                self.zenoh.liveliness().declare_token(key).undeclare()
                return
            if not is_query:
                self.zenoh.put(key, body)
                return
            answered = False
            for reply in self.zenoh.get(key, payload=body, timeout=QUERY_TIMEOUT_S):
                answered = True
                with self._lock:
                    if reply.ok is not None:
                        self.reply_ok += 1
                    else:
                        self.reply_err += 1
                        code = _error_code(reply.err.payload.to_bytes())
                        if code is not None and code not in ERROR_CODES:
                            self.unknown_codes.append(code)
            if not answered:  # every key queried here has a service that answers it
                with self._lock:
                    self.hangs.append(key)
        except zenoh.ZError:
            with self._lock:
                self.rejected_locally += 1

    def storm(self, count: int, workers: int = 8) -> None:
        kinds = itertools.islice(itertools.cycle(CLASSES), count)
        with ThreadPoolExecutor(workers) as pool:
            list(pool.map(self.one, enumerate(kinds)))

    def burst(self, rate: int, seconds: float) -> int:
        """`rate` inputs a second on one user's input key, hostile and valid-looking alike;
        its window (time.monotonic()) in `burst_window`."""
        key = keys.session_key("fuzz0", "s0", "input")
        self.burst_window[0] = time.monotonic()
        sent, start = 0, time.perf_counter()
        while time.perf_counter() - start < seconds:
            due = int((time.perf_counter() - start) * rate)
            while sent < due:
                self.zenoh.put(key, _payload(CLASSES[sent % len(CLASSES)], self.rng))
                sent += 1
            time.sleep(0.001)
        self.burst_window[1] = time.monotonic()
        self.sent["burst"] += sent
        return sent


def _error_code(payload: bytes) -> str | None:
    """A service's error reply's code (None: not a service's: Zenoh's own, or no JSON)."""
    try:
        body = loads(payload)
    except Exception:
        return None
    return str(body.get("code")) if isinstance(body, dict) else None


class _Clean:
    """The clean user's session in lockstep: the round trip from an input to the next state."""

    def __init__(self, zsession: zenoh.Session):
        self.states: list[dict] = []
        self._new = threading.Condition()
        self.client = SessionClient.start(
            zsession,
            CLEAN,
            SessionOptions(session=CLEAN_SESSION, seed=2, arbitration="timid", clock="sim"),
            {"state": self._on_state},
        )
        self.states.append(self.client.next_episode()["state"])  # the episode's first

    def _on_state(self, payload: bytes) -> None:
        state = STATE.parse(payload)
        with self._new:
            self.states.append(state)
            self._new.notify_all()

    def round_trips(self, ticks: int, stamps: list[float] | None = None) -> list[float]:
        """`ticks` round trips, ms; each one's start (time.monotonic(), the host's one clock
        across processes) appended to `stamps` if given."""
        out = []
        for _ in range(ticks):
            with self._new:
                self._new.wait_for(lambda: self.states, 10.0)
                tick = self.states[-1]["tick"]
            started = time.perf_counter()
            if stamps is not None:
                stamps.append(time.monotonic())
            self.client.send(UserInput(np.array([0.0, 0.0, 0.0]), np.zeros(3)), tick=tick)
            with self._new:
                if not self._new.wait_for(lambda t=tick: self.states[-1]["tick"] > t, 10.0):
                    raise RuntimeError(f"the clean session stalled at tick {tick}")
            out.append((time.perf_counter() - started) * 1e3)
        return out


def _frames(rng: np.random.Generator, count: int) -> list[str | bytes]:
    """Hostile websocket frames for the pages' server: hellos of every odd kind, requests
    before a hello and after, bodies of every class, binary and oversized frames."""
    import json

    out: list[str | bytes] = []
    for i in range(count):
        kind = i % 8
        name = NAMES[int(rng.integers(len(NAMES)))]
        if kind == 0:
            out.append(json.dumps({"schema": "ui.hello/1", "role": "participant", "user": name}))
        elif kind == 1:
            out.append(json.dumps({"schema": "ui.hello/1", "role": ["root", None, 7][i % 3]}))
        elif kind == 2:  # a request carrying a hostile wire body
            body = _payload(CLASSES[i % len(CLASSES)], rng).decode("latin-1")
            out.append(json.dumps({"schema": "ui.request/1", "id": i, "body": body}))
        elif kind == 3:  # an experimenter's request from whoever this page is
            wanted = {"schema": "ui.history/1", "user": name}
            out.append(json.dumps({"schema": "ui.request/1", "id": i, "body": wanted}))
        elif kind == 4:
            out.append(rng.bytes(64))  # a binary frame
        elif kind == 5:
            out.append("{" * 5000)
        elif kind == 6:
            out.append("x" * (70 * 1024))  # past the 64 KiB frame limit
        else:
            start = {"schema": "assist.session.start/1", "clock": "sim", "seed": -1}
            out.append(json.dumps({"schema": "ui.request/1", "id": i, "body": start}))
    return out


async def _storm_pages(url: str, frames: list, pages: int) -> dict:
    """The frames over `pages` websockets at once; what came back, and how many had none."""
    import asyncio

    import aiohttp

    counts: Counter = Counter()

    async def one_page(share: list) -> None:
        """A page's frames in turn; a page the server closes (a binary frame) opens again."""
        async with aiohttp.ClientSession() as client:
            left = list(share)
            while left:
                async with client.ws_connect(url) as ws:
                    while left:
                        frame = left.pop(0)
                        if isinstance(frame, bytes):
                            await ws.send_bytes(frame)
                        else:
                            await ws.send_str(frame)
                        counts["frames"] += 1
                        try:
                            reply = await asyncio.wait_for(ws.receive(), QUERY_TIMEOUT_S)
                        except TimeoutError:
                            counts["silent"] += 1  # a frame answered by no event: counted
                            continue
                        if reply.type in (aiohttp.WSMsgType.CLOSE, aiohttp.WSMsgType.CLOSED):
                            counts["closed"] += 1
                            break
                        counts["answered"] += 1

    shares = [frames[i::pages] for i in range(pages)]
    await asyncio.gather(*(one_page(share) for share in shares))
    return dict(counts)


def _attack(endpoints, messages: int, rate: int, burst_s: float, seed: int, results, ui=None):
    """The fuzzer's process: the burst, then the rest of the storm (a share of it as
    websocket frames to the pages' server at `ui`); its counts sent back."""
    import asyncio

    pages: dict = {}
    config = zenoh_config(connect=endpoints)
    # a participant's client on another host, as a lab's are, which shared memory cannot
    # reach (a local one can: the secure profile turns it off, docs/security.md)
    config.insert_json5("transport/shared_memory/enabled", "false")
    with zenoh.open(config) as zsession:
        fuzzer = _Fuzzer(zsession, seed)
        fuzzer.burst(rate, burst_s)
        rest = max(0, messages - fuzzer.sent["burst"])
        frames = rest // 10 if ui else 0
        if frames:
            url = ui.replace("http://", "ws://").rstrip("/") + "/ws"
            pages = asyncio.run(_storm_pages(url, _frames(fuzzer.rng, frames), pages=8))
            fuzzer.sent["ui_frames"] += pages.get("frames", 0)
        fuzzer.storm(rest - frames)
    results.send(
        {
            "pages": pages,
            "sent": dict(fuzzer.sent),
            "reply_err": fuzzer.reply_err,
            "reply_ok": fuzzer.reply_ok,
            "hangs": fuzzer.hangs,
            "unknown_codes": fuzzer.unknown_codes,
            "rejected_locally": fuzzer.rejected_locally,
            "cpu_s": cpu_seconds(os.getpid()),
            "burst_window": fuzzer.burst_window,
        }
    )


def _start_pages(endpoints: list[str], folder: Path):
    """`assist ui` as a child on a port the kernel chooses; (process, its URL)."""
    import subprocess
    import sys

    command = [sys.executable, "-m", "cli", "ui", "--port", "0", "--db", str(folder / "assist.db")]
    for endpoint in endpoints:
        command += ["-e", endpoint]
    proc = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    line = proc.stdout.readline() if proc.stdout else ""
    if not line.startswith("participants: "):
        said = proc.stderr.read().strip() if proc.stderr else ""
        raise RuntimeError(f"assist ui did not start (exit {proc.wait()}): {said}")
    return proc, line.split()[1].split("?")[0]


def _pages_answer(url: str) -> bool:
    """Whether the pages' server still answers (its /health)."""
    import urllib.request

    try:
        with urllib.request.urlopen(url + "health", timeout=5) as reply:
            return reply.status == 200
    except OSError:
        return False


def _stop_pages(proc) -> None:
    import signal

    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(5)
        except Exception:
            proc.kill()


def _store_rows(path: Path) -> set[tuple]:
    """Every row of the store, by table, but the clean user's (its session's demos, the
    model versions and feedback they make): what no hostile message may change. The clean
    user's other sessions (the fuzzer's `other_users` name them) are in."""
    db = sqlite3.connect(f"file:{path}?mode=ro", uri=True)
    try:
        out: set[tuple] = set()
        tables = [r[0] for r in db.execute("SELECT name FROM sqlite_master WHERE type='table'")]
        for table in tables:
            columns = [r[1] for r in db.execute(f"PRAGMA table_info({table})")]
            if "user" not in columns:
                continue
            where, args = ("user != ?", [CLEAN])
            if "session" in columns:
                where, args = ("(user != ? OR session != ?)", [CLEAN, CLEAN_SESSION])
            query = f"SELECT * FROM {table} WHERE {where}"  # a table of the store's own
            out |= {(table, *map(str, row)) for row in db.execute(query, args)}
        return out
    finally:
        db.close()


def main(options: argparse.Namespace) -> dict:
    started = time.monotonic()
    with contextlib.ExitStack() as stack:
        folder = Path(stack.enter_context(tempfile.TemporaryDirectory(prefix="fuzz-")))
        if options.keep:  # the store and the services' log, to look into (a failed run's too)
            stack.callback(_keep, folder, options.keep)
        store = folder / "assist.db"
        supervisor = Supervisor.on_free_ports(
            extra={"goal-learner": ["--db", str(store)]}, log_path=folder / "services.log"
        )
        stack.enter_context(supervisor)
        supervisor.wait_ready()
        config = zenoh_config(connect=supervisor.client_endpoints())
        clean_z = stack.enter_context(zenoh.open(config))
        pids = {name: proc.pid for name, proc in supervisor.procs.items()}
        clean = _Clean(clean_z)
        before = clean.round_trips(TICKS)
        rows_before = _store_rows(store)
        rss_before = {name: resident_mb(pid) for name, pid in pids.items()}
        storm: list[float] = []  # every round trip while the fuzzer runs
        stamps: list[float] = []  # when each began
        # the fuzzer in a process of its own: in this one it would take the clean session's
        # interpreter lock, and the clean session's times would be the fuzzer's
        context = multiprocessing.get_context("spawn")
        receiving, sending = context.Pipe(duplex=False)
        ui, url = _start_pages(supervisor.client_endpoints(), folder)
        stack.callback(_stop_pages, ui)
        args = (supervisor.client_endpoints(), options.messages, options.burst_rate)
        attacker = context.Process(
            target=_attack,
            args=(*args, options.burst_s, options.seed, sending, url),
            daemon=True,
        )
        cpu_before = {name: cpu_seconds(pid, gone=0.0) for name, pid in pids.items()}
        cpu_before["clean"] = cpu_seconds(os.getpid())
        storm_started = time.monotonic()
        attacker.start()
        while attacker.is_alive() and not receiving.poll():
            storm += clean.round_trips(10, stamps)
        fuzzer = receiving.recv()
        attacker.join(30)
        storm_s = time.monotonic() - storm_started
        cpu = {name: cpu_seconds(pid, gone=0.0) - cpu_before[name] for name, pid in pids.items()}
        cpu["clean"] = cpu_seconds(os.getpid()) - cpu_before["clean"]
        cpu["fuzzer"] = fuzzer["cpu_s"]
        time.sleep(2.0)  # the services' queues drain
        after = clean.round_trips(TICKS)
        # with the clean session as it was before: ending it frees its world (the robot's
        # -60 MB) and hands its long demo to the goal-learner (+120 MB), neither the storm's
        rss_after = {name: resident_mb(proc.pid) for name, proc in supervisor.procs.items()}
        clean.client.end()
        clean.client.close()
        crashes = supervisor.restarts + sum(
            proc.pid != pids[name] or proc.poll() is not None
            for name, proc in supervisor.procs.items()
        )
        crashes += ui.poll() is not None  # the pages' server too
        pages_alive = _pages_answer(url)
        refused = 0
        for name in SERVICE_NAMES:
            with contextlib.suppress(Exception):
                counters = service_stats(clean_z, name).get("counters", {})
                refused += sum(v for k, v in counters.items() if k.startswith("refused."))
        rows_after = _store_rows(store)
        first, last = fuzzer["burst_window"]
        during = [ms for ms, at in zip(storm, stamps, strict=True) if first <= at <= last]
        p99 = {
            name: percentiles(samples, 99)[0] if samples else float("nan")
            for name, samples in (
                ("before", before),
                ("during", during),
                ("storm", storm),
                ("after", after),
            )
        }
        figures = {
            "messages": sum(fuzzer["sent"].values()),
            "by_class": fuzzer["sent"],
            "crashes": crashes,
            "hangs": len(fuzzer["hangs"]),
            "store_changes": len(rows_before ^ rows_after),  # rows added, gone or changed
            "rss_growth_mb": sum(rss_after.values()) - sum(rss_before.values()),
            "rss_growth_mb_by_service": {
                name: rss_after[name] - rss_before[name] for name in rss_after
            },
            "refused": refused,
            "reply_err": fuzzer["reply_err"],
            "reply_ok": fuzzer["reply_ok"],
            "unknown_error_codes": sorted(set(fuzzer["unknown_codes"])),
            "rejected_by_zenoh": fuzzer["rejected_locally"],
            "before": {"p99_ms": p99["before"], "n": len(before)},
            "during": {"p99_ms": p99["during"], "n": len(during)},
            "after": {"p99_ms": p99["after"], "n": len(after)},
            "during_ratio": p99["during"] / p99["before"],
            "after_ratio": p99["after"] / p99["before"],
            "storm": {"p99_ms": p99["storm"], "n": len(storm)},
            "storm_ratio": p99["storm"] / p99["before"],
            "burst_rate": fuzzer["sent"].get("burst", 0) / max(last - first, 1e-9),
            "hung_keys": sorted(set(fuzzer["hangs"]))[:10],
            "pages": {**fuzzer["pages"], "alive_after": pages_alive},
            "storm_s": storm_s,
            "cores_during": {name: round(t / storm_s, 3) for name, t in cpu.items()},
            "elapsed_s": time.monotonic() - started,
        }
    return figures


def _keep(folder: Path, where: str) -> None:
    import shutil

    shutil.copytree(folder, where, dirs_exist_ok=True)


def report(figures: dict) -> list[str]:
    return [
        f"{figures['messages']} hostile messages: {figures['crashes']} crashes, "
        f"{figures['hangs']} hangs, {figures['store_changes']} store changes, RSS "
        f"{figures['rss_growth_mb']:+.1f} MB, {figures['refused']} refused, "
        f"{figures['reply_err']} error replies",
        f"the clean session's p99: before {figures['before']['p99_ms']:.2f} ms, during "
        f"{figures['during']['p99_ms']:.2f} ms (x{figures['during_ratio']:.2f}), after "
        f"{figures['after']['p99_ms']:.2f} ms (x{figures['after_ratio']:.2f}); over the "
        f"whole storm {figures['storm']['p99_ms']:.2f} ms (x{figures['storm_ratio']:.2f})",
    ]
