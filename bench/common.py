"""What the service benchmarks share: percentiles, and a session's robot-side figures."""

from __future__ import annotations

import time

import numpy as np

from protocols import keys
from protocols.messages import STATS
from services.bus import alive_services, query


def add_run_flags(parser, seed: int, workers: int, plot: str | None = None, what: str = "") -> None:
    """The flags of a benchmark of simulated users: its seed, its processes, its PNG (of
    `what`; no flag where `plot` is None: the benchmark draws nothing) and its progress
    bar."""
    from cli.args import integer

    parser.add_argument("--seed", type=integer(0), default=seed, help=f"seed ({seed})")
    parser.add_argument(
        "--workers", type=integer(1), default=workers, help=f"processes ({workers})"
    )
    if plot is not None:
        parser.add_argument("--plot", default=plot, help=f"PNG of {what} ({plot}); '' for none")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def run_jobs(function, jobs: list, workers: int, progress=None) -> list:
    """`function` on each job in a pool of `workers` processes, results in the jobs' order;
    `progress` (a bar) counts each one done."""
    from concurrent.futures import ProcessPoolExecutor

    from sim.workers import SPAWN, quiet_on_interrupt

    results = []
    with ProcessPoolExecutor(
        max_workers=workers, mp_context=SPAWN, initializer=quiet_on_interrupt
    ) as pool:
        for result in pool.map(function, jobs):
            results.append(result)
            if progress is not None:
                progress.update(1)
    return results


def percentiles(samples, *qs: float) -> list[float]:
    if len(samples) == 0:
        return [float("nan")] * len(qs)
    return [float(v) for v in np.percentile(np.asarray(samples, dtype=float), qs)]


def robot_stats(zsession, user: str, session: str) -> dict:
    """The robot's own record of one session: commands received, and for each accepted
    command the ms from the input's stamp to acceptance and to the physics step applying it."""
    return query(zsession, keys.robot_key(user, session, "stats"), b"", STATS)


def service_stats(zsession, service: str) -> dict:
    """A service's stats reply: its counters and its own figures."""
    return query(zsession, keys.stats_key(service), b"", STATS, timeout=5.0)


def every_instance_stats(zsession, service: str) -> list[dict]:
    """The stats reply of each instance of a service (several assist services)."""
    import zenoh

    return [
        STATS.parse(reply.ok.payload.to_bytes())
        for reply in zsession.get(
            keys.stats_key(service),
            timeout=5.0,
            target=zenoh.QueryTarget.ALL,
            consolidation=zenoh.ConsolidationMode.NONE,  # all on one key: keep each
        )
        if reply.ok is not None
    ]


def wait_restarted(zsession, supervisor, name: str, old_pid: int, timeout: float = 60.0):
    """Until a killed service runs again in a new process and its liveliness token is back."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        proc = supervisor.procs.get(name)
        if proc is not None and proc.pid != old_pid and proc.poll() is None:
            instances = alive_services(zsession, timeout=0.3).get(name, [])
            if any(i.endswith(f"-{proc.pid}") for i in instances):
                return
        time.sleep(0.05)
    raise RuntimeError(f"{name} did not come back within {timeout:.0f} s")
