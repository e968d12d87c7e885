"""assist bench faults: limits, deadman, demos, order, leases and stopping under faults.

    assist bench faults --json
    assist bench faults --only limits,deadman --seconds 10

Each part starts services of its own on free loopback ports and does to them what an
operator would: extreme and bursty commands (limits.py: `limits`, `deadman`), SIGKILLs of
the goal-learner and the assist service during a stream of episodes (demos.py: `demos`),
four real-clock users switching episodes (order.py: `order`), killed clients and assist
services (leases.py: `leases`) and Ctrl-C under load (stop.py: `stop`). Seeded; every part
bounded in time; the JSON has one object per part.
"""

from __future__ import annotations

import argparse
import sys

import zenoh

from cli.args import integer, number
from cli.progress import progress_bar

PARTS = ("limits", "deadman", "demos", "order", "leases", "stop")
TARGETS = {  # part -> (key, bound, kind): what docs/services.md promises
    "limits": [
        ("position_violations", 0, "=="),
        ("velocity_violations", 0, "=="),
        ("max_velocity_ratio", 1.0, "<="),
        ("acceleration_violations", 0, "=="),
        ("max_acceleration_ratio", 1.0, "<="),
        ("jerk_violations", 0, "=="),
        ("max_jerk_ratio", 1.0, "<="),
        ("max_hand_speed_mps", "hand_speed_cap_mps", "<="),  # a bound named: that figure
        ("max_hand_acceleration_ratio", 1.0, "<="),
        ("max_hand_rotational_acceleration_ratio", 1.0, "<="),
    ],
    # the arm cannot stop faster than its deceleration limits allow (`braking_ms`): the
    # deadman's promise is what it takes beyond that
    "deadman": [("still_after_braking_ms_p99", 100.0, "<=")],
    "demos": [("lost", 0, "=="), ("duplicated", 0, "==")],
    "order": [("violations", 0, "==")],
    "leases": [("leaked_sessions", 0, "=="), ("leaked_worlds", 0, "==")],
    "stop": [("p99_s", 2.0, "<="), ("sigkill_fallbacks", 0, "==")],
}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--only", default=",".join(PARTS), help=f"parts to run, of {','.join(PARTS)} (all)"
    )
    parser.add_argument("--seed", type=integer(0), default=0, help="seed (0)")
    parser.add_argument(
        "--seconds", type=number(1.0), default=60.0, help="seconds of extreme input (60)"
    )
    parser.add_argument("--trials", type=integer(1), default=30, help="deadman trials (30)")
    parser.add_argument(
        "--learner-kills", type=integer(0), default=50, help="SIGKILLs of the goal-learner (50)"
    )
    parser.add_argument(
        "--assist-kills", type=integer(0), default=10, help="SIGKILLs of the assist service (10)"
    )
    parser.add_argument("--switches", type=integer(1), default=8, help="switches per user (8)")
    parser.add_argument("--clients", type=integer(0), default=5, help="clients killed (5)")
    parser.add_argument(
        "--orphans", type=integer(0), default=3, help="assist services killed under a session (3)"
    )
    parser.add_argument("--cycles", type=integer(1), default=20, help="Ctrl-C cycles (20)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def _parts(text: str) -> list[str]:
    parts = [p.strip() for p in text.split(",") if p.strip()]
    unknown = [p for p in parts if p not in PARTS]
    if unknown or not parts:
        raise SystemExit(f"assist bench faults: --only takes some of {','.join(PARTS)}")
    return parts


def main(options: argparse.Namespace) -> dict:
    parts = _parts(options.only)
    steps = {  # progress steps of each run: limits and deadman are one run
        "limits": 1 + options.trials * ("deadman" in parts),
        "demos": options.learner_kills + options.assist_kills,
        "order": 1,
        "leases": 1,
        "stop": options.cycles,
    }
    runs = [r for r in steps if r in parts or (r == "limits" and "deadman" in parts)]
    figures: dict[str, dict] = {}
    with progress_bar(sum(steps[r] for r in runs), options.no_progress, "step", "faults") as bar:
        for run in runs:
            calls = [0]

            def step(done: int, total: int, calls: list[int] = calls) -> None:
                calls[0] += 1
                bar.update(1)

            figures.update(_run(run, parts, options, step))
            bar.update(max(0, steps[run] - calls[0]))
    figures["targets"] = _targets(figures)
    return figures


def _run(run: str, parts: list[str], options, step) -> dict:
    seed = options.seed
    if run == "limits":
        from bench.faults.limits import limits_and_deadman

        trials = options.trials if "deadman" in parts else 0
        both = limits_and_deadman(options.seconds if "limits" in parts else 0.0, trials, seed, step)
        return {k: v for k, v in both.items() if k in parts}
    if run == "demos":
        from bench.faults.demos import demo_faults

        return {"demos": demo_faults(options.learner_kills, options.assist_kills, seed, step)}
    if run == "stop":
        from bench.faults.stop import stop_cycles

        return {"stop": stop_cycles(options.cycles, seed, step)}
    return {run: _with_services(run, options)}


def _with_services(part: str, options) -> dict:
    """order and leases: on one set of services of their own."""
    import tempfile
    from pathlib import Path

    from clients.session import wait_for_services
    from services.bus import zenoh_config
    from services.supervisor import Supervisor

    with tempfile.TemporaryDirectory(prefix="assist-faults-") as folder:
        db = str(Path(folder) / "assist.db")
        log = Path(folder) / "services.log"
        with Supervisor.on_free_ports(
            extra={"goal-learner": ["--db", db]}, log_path=log
        ) as services:
            services.wait_ready()
            config = zenoh_config(connect=services.client_endpoints())
            with zenoh.open(config) as zsession:
                wait_for_services(zsession, timeout=30.0)
                if part == "order":
                    from bench.faults.order import order_under_load

                    return order_under_load(zsession, options.switches, options.seed)
                from bench.faults.leases import lease_faults

                return lease_faults(
                    zsession, services, options.clients, options.orphans, options.seed
                )


def _targets(figures: dict) -> dict:
    """Each target of the parts run: its figure, its bound, met or not."""
    out = {}
    for part, checks in TARGETS.items():
        if part not in figures:
            continue
        for key, bound, kind in checks:
            value = figures[part][key]
            if isinstance(bound, str):
                bound = figures[part][bound]
            met = value == bound if kind == "==" else value <= bound
            out[f"{part}.{key}"] = {"value": value, "bound": f"{kind} {bound}", "met": bool(met)}
    return out


def report(figures: dict) -> list[str]:
    lines = []
    for part in PARTS:
        if part not in figures:
            continue
        shown = ", ".join(
            f"{k} {v:.3g}" if isinstance(v, float) else f"{k} {v}"
            for k, v in figures[part].items()
            if not isinstance(v, list | dict)
        )
        lines.append(f"{part:<8} {shown}")
    for name, target in figures["targets"].items():
        lines.append(
            f"{name:<28} {target['value']:.4g} {target['bound']:<8} "
            f"{'met' if target['met'] else 'NOT met'}"
        )
    sys.stdout.flush()
    return lines
