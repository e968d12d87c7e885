"""Start every service (services/registry.py) as its own process, wait until all are live,
stop them all.

`assist up` and `assist demo` use it; so do the tests and the benchmarks. A child gets
SIGTERM if its parent dies (prctl), so no service outlives the command that started it.
A service that exits on its own is restarted (after half a second), which is how a robot
service killed mid-session comes back; one that dies within START_WINDOW_S of starting
MAX_START_FAILURES times in a row is given up (`failed` says why, with the last line it
wrote). Each child's stderr is relayed line by line (to the log, or this process's stderr).

Stopping (`stop()`, Ctrl-C on `assist up`): SIGINT to each service, SIGKILL to any still
there after STOP_GRACE_S (counted in `sigkills`; none in the normal case, where every
service is gone in well under a second). Each child runs in a process group of its own, so
a terminal's Ctrl-C reaches only the supervisor, which signals each child once; a service
(install_stop_signals) takes its first SIGINT or SIGTERM as "stop" and ignores a repeat
that comes while it is closing.
"""

from __future__ import annotations

import contextlib
import ctypes
import logging
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

from services.bus import DEFAULT_ENDPOINTS, alive_services, zenoh_config
from services.ports import PortLease, loopback_endpoint, reserve_ports
from services.registry import SERVICE_NAMES

log = logging.getLogger("assist.supervisor")
ROOT = Path(__file__).resolve().parents[1]
STOP_GRACE_S = 1.5
REPEAT_IGNORED_S = 1.0  # a second stop signal sooner than this after the first is ignored
RESTART_DELAY_S = 0.5
START_WINDOW_S = 10.0  # a service that exits sooner than this after starting died at start
MAX_START_FAILURES = 3


def die_with_parent() -> None:
    libc = ctypes.CDLL("libc.so.6", use_errno=True)
    libc.prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG


@dataclass
class Supervisor:
    """The services' processes. `endpoints` maps a service to where it listens (peer mode);
    `flags` are zenoh flags for every child (mode, connect, config, --cfg); `extra` a
    service's own flags, by service."""

    endpoints: dict[str, str] = field(default_factory=lambda: dict(DEFAULT_ENDPOINTS))
    services: tuple[str, ...] = SERVICE_NAMES
    extra: dict[str, list[str]] = field(default_factory=dict)
    flags: list[str] = field(default_factory=list)
    mode: str = "peer"
    connect: list[str] = field(default_factory=list)
    restart: bool = True
    verbose: bool = False
    log_path: Path | None = None
    procs: dict[str, subprocess.Popen] = field(default_factory=dict)
    restarts: int = 0
    restarted: dict[str, int] = field(default_factory=dict)  # restarts, by service
    sigkills: int = 0  # services that needed the SIGKILL fallback at stop
    failed: str | None = None  # why a service was given up
    scratch: Path | None = None  # a folder of this run's own, removed at stop
    ports: PortLease | None = None  # the ports of a run of its own, held until stop
    auth: str | None = None  # a users file: every child logs in as the services (secure)
    profile: Path | None = None  # a folder: each service's CPU profile (services/profiling.py)

    def __post_init__(self) -> None:
        given = self.extra.get("goal-learner", [])
        if "--db" in given and "--db" not in self.extra.get("legibility", []):
            # the store's two writers (one per role) write the same file
            db = given[given.index("--db") + 1]
            self.extra = {
                **self.extra,
                "legibility": [*self.extra.get("legibility", []), "--db", db],
            }
        self._stopping = threading.Event()
        self._log = open(self.log_path, "ab") if self.log_path else None  # noqa: SIM115
        self._monitor: threading.Thread | None = None
        self._spawned: dict[str, float] = {}
        self._start_failures: dict[str, int] = {}
        self._given_up: str | None = None
        self.last_words: dict[str, str] = {}
        self._recorders: list[subprocess.Popen] = []
        self._profiling = False  # from when every service is ready: their running cost
        if self.profile is not None:
            from services.profiling import py_spy

            py_spy()  # missing, said before anything starts

    @classmethod
    def on_free_ports(cls, services: tuple[str, ...] = SERVICE_NAMES, **options) -> Supervisor:
        """Peers on free loopback ports: for a run of its own (a test, a benchmark, a demo),
        whose assist service has an outbox of its own (removed at stop), unless told one."""
        ports = reserve_ports(len(services))
        endpoints = dict(zip(services, ports.endpoints(), strict=True))
        extra = {name: list(flags) for name, flags in options.pop("extra", {}).items()}
        scratch = None
        if "assist" in services and "--outbox" not in extra.get("assist", []):
            scratch = Path(tempfile.mkdtemp(prefix="assist-run-"))
            extra.setdefault("assist", []).extend(["--outbox", str(scratch / "outbox.db")])
        return cls(
            endpoints=endpoints,
            services=services,
            extra=extra,
            scratch=scratch,
            ports=ports,
            **options,
        )

    def command(self, name: str) -> list[str]:
        cmd = [sys.executable, "-m", "cli"]
        if self.verbose:
            cmd.append("-v")
        cmd += ["serve", name, "-m", self.mode, *self.flags, *self.extra.get(name, [])]
        if self.auth:
            cmd += ["--auth", self.auth]
        for endpoint in self.connect:
            cmd += ["-e", endpoint]
        if self.mode != "client":
            cmd += ["-l", self.endpoints[name]]
            for other, endpoint in self.endpoints.items():
                if other != name and other in self.services and self.mode == "peer":
                    cmd += ["-e", endpoint]
        return cmd

    def spawn(self, name: str) -> subprocess.Popen:
        proc = subprocess.Popen(
            self.command(name),
            stdin=subprocess.DEVNULL,
            stdout=self._log or None,
            stderr=subprocess.PIPE,
            preexec_fn=die_with_parent,
            process_group=0,  # a terminal's Ctrl-C reaches the supervisor, not its children
            cwd=ROOT,
        )
        self.procs[name], self._spawned[name] = proc, time.monotonic()
        threading.Thread(target=self._relay, args=(name, proc), daemon=True).start()
        if self._profiling:  # a restart, once the others are being profiled
            self._record(name, proc)
        log.info("service=%s pid=%d started", name, proc.pid)
        return proc

    def _record(self, name: str, proc: subprocess.Popen) -> None:
        from services.profiling import record

        self._recorders.append(record(proc.pid, name, self.profile))

    def _relay(self, name: str, proc: subprocess.Popen) -> None:
        """The child's stderr, line by line, to the log (or ours); its last line kept."""
        sink = self._log or sys.stderr.buffer
        for line in proc.stderr:
            if line.strip():
                self.last_words[name] = line.decode(errors="replace").strip()
            with contextlib.suppress(ValueError, OSError):  # the log closed at stop
                sink.write(line)
                sink.flush()

    def start(self) -> None:
        for name in self.services:
            self.spawn(name)
        self._monitor = threading.Thread(target=self._watch, daemon=True)
        self._monitor.start()

    def client_endpoints(self) -> list[str]:
        """Where a client connects to reach these services."""
        if self.mode == "client" or not self.endpoints:
            return list(self.connect)
        return [*(self.endpoints[n] for n in self.services), *self.connect]

    def client_mode(self) -> str:
        return "client" if self.mode == "client" else "peer"

    def wait_ready(self, timeout: float = 60.0) -> None:
        """Until every service's liveliness token is seen, or TimeoutError."""
        import zenoh

        config = zenoh_config(
            connect=self.client_endpoints(), mode=self.client_mode(), auth=self.auth
        )
        deadline = time.monotonic() + timeout
        with zenoh.open(config) as zsession:
            while True:
                alive = alive_services(zsession, timeout=0.5)
                if all(name in alive for name in self.services):
                    if self.profile is not None and not self._profiling:
                        self._profiling = True
                        for name, proc in self.procs.items():
                            self._record(name, proc)
                    return
                if self.failed:
                    raise RuntimeError(self.failed)
                for name, proc in self.procs.items():
                    if proc.poll() is not None and not self.restart:
                        raise RuntimeError(f"service {name} exited with {proc.returncode}")
                if time.monotonic() > deadline:
                    missing = [n for n in self.services if n not in alive]
                    raise TimeoutError(
                        f"services not live after {timeout:.0f} s: {', '.join(missing)}"
                    )
                time.sleep(0.1)

    def _watch(self) -> None:
        while not self._stopping.wait(0.1):
            for name, proc in list(self.procs.items()):
                if proc.poll() is None or self._stopping.is_set() or name == self._given_up:
                    continue
                log.warning("service=%s pid=%d exited with %s", name, proc.pid, proc.returncode)
                if not self._may_restart(name, proc):
                    continue
                if self.restart:
                    if self._stopping.wait(RESTART_DELAY_S):
                        return
                    self.restarts += 1
                    self.restarted[name] = self.restarted.get(name, 0) + 1
                    self.spawn(name)

    def _may_restart(self, name: str, proc: subprocess.Popen) -> bool:
        """Count a death at start; False (and `failed` says why) once the service has died
        at start too often in a row. A SIGKILL is no failure of the service's own: someone
        killed it (an operator, a fault benchmark, the OOM killer), and it comes back."""
        killed = proc.returncode == -signal.SIGKILL
        early = time.monotonic() - self._spawned[name] < START_WINDOW_S and not killed
        failures = self._start_failures[name] = (self._start_failures.get(name, 0) + 1) * early
        if failures < MAX_START_FAILURES:
            return True
        last = self.last_words.get(name, "no output")
        self.failed = (
            f"{name} exited with {proc.returncode} at start {failures} times in a row "
            f"(within {START_WINDOW_S:.0f} s each): {last}"
        )
        self._given_up = name
        log.error("service=%s given up: %s", name, self.failed)
        return False

    def stop(self) -> None:
        """SIGINT to every service, SIGKILL to any still there after the grace period."""
        self._stopping.set()
        if self._monitor is not None:
            self._monitor.join(timeout=1.0)
        for proc in self.procs.values():
            if proc.poll() is None:
                with contextlib.suppress(ProcessLookupError):
                    proc.send_signal(signal.SIGINT)
        deadline = time.monotonic() + STOP_GRACE_S
        for name, proc in self.procs.items():
            try:
                proc.wait(timeout=max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                log.warning("service=%s pid=%d did not stop in time: killed", name, proc.pid)
                self.sigkills += 1
                proc.kill()
                proc.wait()
        if self._recorders:
            from services.profiling import finish

            log.info("profiles in %s", finish(self._recorders, self.profile))
        if self._log is not None:
            self._log.close()
        if self.scratch is not None:
            shutil.rmtree(self.scratch, ignore_errors=True)
        if self.ports is not None:
            self.ports.release()

    def __enter__(self):
        self.start()
        return self

    def __exit__(self, *exc) -> None:
        self.stop()


@contextlib.contextmanager
def local_router(endpoint: str | None = None):
    """`assist router` on a loopback endpoint (one reserved for it when not given) for the
    length of a with-block; yields the endpoint once the router listens (a client may
    connect then)."""
    with contextlib.ExitStack() as held:
        endpoint = endpoint or held.enter_context(loopback_endpoint())
        yield from _router_at(endpoint)


def _router_at(endpoint: str):
    router = subprocess.Popen(
        [sys.executable, "-m", "cli", "router", "-l", endpoint],
        stdout=subprocess.PIPE,
        text=True,
        preexec_fn=die_with_parent,
        cwd=ROOT,
    )
    try:
        line = router.stdout.readline()
        if "router listening" not in line:
            raise RuntimeError(f"assist router did not start (exit {router.wait()})")
        yield endpoint
    finally:
        if router.poll() is None:
            router.send_signal(signal.SIGINT)
        router.wait(timeout=5)


def endpoint_in_use(endpoint: str) -> bool:
    """Whether a `tcp/HOST:PORT` endpoint's port is already taken on this host (other
    kinds of endpoint are not checked)."""
    import socket

    kind, _, address = endpoint.partition("/")
    host, _, port = address.rpartition(":")
    if kind != "tcp" or not port.isdigit():
        return False
    host = host.strip("[]")
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    try:
        with socket.socket(family) as probe:
            probe.bind((host, int(port)))
    except OSError:
        return True
    return False


def running_at(endpoints: list[str]) -> str:
    """Who listens at endpoints already in use, in words: the assist services alive there
    (name and pid), or that something else holds them."""
    import zenoh

    config = zenoh_config(connect=endpoints, mode="client")
    config.insert_json5("transport/unicast/open_timeout", "1000")  # ms: a mute listener
    try:
        with zenoh.open(config) as zsession:
            alive = alive_services(zsession, timeout=1.0)
    except zenoh.ZError:
        alive = {}
    if not alive:
        return f"{', '.join(endpoints)} in use by a program that is not an assist service"
    running = ", ".join(
        f"{name} (pid {instance.rpartition('-')[2]})"
        for name, instances in sorted(alive.items())
        for instance in instances
    )
    return f"{', '.join(endpoints)} in use: {running} already run there"


def install_stop_signals(stop: threading.Event | None = None) -> None:
    """SIGINT and SIGTERM stop the program as Ctrl-C does: the first one sets `stop`, or,
    without one, raises KeyboardInterrupt (through the program's finally blocks). A repeat
    within REPEAT_IGNORED_S of the first is ignored, so that a stop in progress is not cut
    short (a terminal signals a whole process group, and a supervisor signals its children
    again); a later one exits at once (status 1), for a stop that hangs."""
    first: list[float] = []

    def _stop(signum, frame):
        if not first:
            first.append(time.monotonic())
            if stop is None:
                raise KeyboardInterrupt
            # not stop.set() here: the main thread may hold the event's lock (in wait())
            threading.Thread(target=stop.set, name="stop-signal", daemon=True).start()
        elif time.monotonic() - first[0] >= REPEAT_IGNORED_S:
            os.write(2, b"assist: stopping did not end, exiting at once\n")
            os._exit(1)

    signal.signal(signal.SIGINT, _stop)
    signal.signal(signal.SIGTERM, _stop)
