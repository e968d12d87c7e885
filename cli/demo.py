"""assist demo: the simulated study of assistance, and the two P compared.

assist demo                       # through the services (started for the run), table + plots
assist demo --quick --json        # one scene per difficulty, one JSON object on stdout
assist demo --in-process          # the same study in worker processes, no services
"""

from __future__ import annotations

import argparse
import contextlib
import json
import logging
import os
import sys
import time
from pathlib import Path

from cli.args import arbitration, integer
from cli.progress import progress_bar
from services.bus import add_zenoh_flags

log = logging.getLogger("assist")
NAME = "demo"
HELP = "run the simulated study of assistance and print its figures"
DESCRIPTION = (
    "Simulated users of every strategy steer a headless PyBullet Panda on easy and hard "
    "tasks under every arbitration mode, with right and wrong predictions; then the "
    "straight-line and the optimised P are compared on tasks with an obstacle in the way. "
    "Each simulated user is a Zenoh client of the robot and assist services (started for "
    "the run unless they are running), on the simulated clock. Prints a table (or --json), "
    "writes PNG plots and demo.json."
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--quick", action="store_true", help="one scene per difficulty")
    parser.add_argument("--seed", type=integer(0), default=0, help="study seed (default 0)")
    parser.add_argument("--scenes", type=integer(1), help="scenes per difficulty (default 12)")
    parser.add_argument(
        "--workers", type=integer(1), default=2, help="worker processes with --in-process (2)"
    )
    parser.add_argument(
        "--modes",
        type=lambda text: tuple(arbitration(m) for m in text.split(",")),
        help="comma-separated arbitration modes: named ones or ramp:LOW:HIGH:ALPHA_MAX "
        "(default none,timid,aggressive)",
    )
    parser.add_argument("--out", default="out/demo", help="folder for plots (default out/demo)")
    parser.add_argument(
        "--gui",
        action="store_true",
        help="watch one scene per difficulty in a PyBullet window, in real time (needs a display)",
    )
    parser.add_argument(
        "--sessions", type=integer(1), default=8, help="simulated users' sessions at once (8)"
    )
    parser.add_argument(
        "--in-process",
        action="store_true",
        help="run the study in worker processes without the services",
    )
    parser.add_argument(
        "--p-scenes",
        type=integer(0),
        help="scenes of each kind (the study's hard ones, wall) on which the straight-line "
        "and the optimised P are compared (default 4, 0 with --quick)",
    )
    parser.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    add_zenoh_flags(parser)


def run(args: argparse.Namespace) -> int:
    from sim.study import StudyConfig

    if args.gui and not os.environ.get("DISPLAY"):
        print("assist demo: --gui needs a display (DISPLAY is not set)", file=sys.stderr)
        return 2
    scenes = args.scenes if args.scenes is not None else (1 if args.quick else 12)
    config = StudyConfig(
        seed=args.seed,
        scenes=1 if args.gui else scenes,
        modes=args.modes or StudyConfig.modes,
        workers=1 if args.gui else args.workers,
        gui=args.gui,
    )
    p_scenes = 0 if args.gui else (args.p_scenes if args.p_scenes is not None else 4)
    if args.quick and args.p_scenes is None:
        p_scenes = 0
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    started = time.perf_counter()
    log.info("demo start seed=%s scenes=%s episodes=%s", config.seed, scenes, config.episodes)
    with _runner(args, out) as runner:
        result, comparison = _run(args, config, runner, p_scenes)
    _report(args, result, comparison, out, time.perf_counter() - started)
    return 0


def _run(args: argparse.Namespace, config, runner, p_scenes: int):
    from sim.study import compare_policies, policy_plans, run_study

    with progress_bar(config.episodes, args.no_progress, "episode", "simulated study") as bar:
        result = run_study(config, runner, on_progress=bar.update)
    if not p_scenes:
        return result, None
    episodes = len(policy_plans(p_scenes, args.seed))  # one episode per session
    with progress_bar(episodes, args.no_progress, "episode", "P: straight vs optimised") as bar:
        return result, compare_policies(p_scenes, runner, args.seed, on_progress=bar.update)


@contextlib.contextmanager
def _runner(args: argparse.Namespace, out: Path):
    """What runs the sessions: worker processes (--in-process, --gui), or the services,
    the running ones if there are, else started on free loopback ports for the run."""
    if args.in_process or args.gui:
        from sim.study import InProcessRunner

        yield InProcessRunner(args.workers, gui=args.gui)
        return
    import zenoh

    from clients.simulated import ServicesRunner
    from services.bus import DEFAULT_CONNECT, alive_services, zenoh_config
    from services.registry import SESSION_SERVICES
    from services.supervisor import Supervisor

    with zenoh.open(zenoh_config(args, connect=DEFAULT_CONNECT)) as probe:
        time.sleep(0.2)
        alive = alive_services(probe, timeout=0.5)
    supervisor = None
    if all(name in alive for name in SESSION_SERVICES):
        config = zenoh_config(args, connect=DEFAULT_CONNECT)
        log.info("demo uses the running services")
    else:  # the study measures assistance with default weights: no learner in its run
        supervisor = Supervisor.on_free_ports(
            SESSION_SERVICES, log_path=out / "services.log", verbose=args.verbose
        )
        supervisor.start()
        config = zenoh_config(connect=supervisor.client_endpoints())
    try:
        if supervisor is not None:
            supervisor.wait_ready()
        with zenoh.open(config) as zsession:
            yield ServicesRunner(zsession, args.sessions)
    finally:
        if supervisor is not None:
            supervisor.stop()


def _report(args, result, comparison: dict | None, out: Path, elapsed_s: float) -> None:
    from sim.report import format_p_comparison, format_table, plots
    from sim.study import summarize

    summary = summarize(result)
    if comparison is not None:
        summary["p_comparison"] = comparison
    summary["elapsed_s"] = elapsed_s
    summary["plots"] = plots(summary, result.trace, out)
    (out / "demo.json").write_text(json.dumps(summary, indent=2))
    if args.json:
        print(json.dumps(summary))
        return
    print(format_table(summary))
    if comparison is not None:
        print(format_p_comparison(comparison))
    print(f"\nplots: {', '.join(summary['plots'].values())}")
    print(f"figures: {out / 'demo.json'}  ({elapsed_s:.0f} s)")
