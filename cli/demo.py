"""assist demo: the simulated study of assistance, the services shown giving the same
episodes, simulated users teaching the goal-learner (its store kept), and on request the two
P compared.

    assist demo                       # in process, a segment again through the services
    assist demo --p-scenes 2          # and the straight-line against the optimised P
    assist eval --db out/demo/latest/assist.db   # then: its model versions scored
    assist demo --quick --json        # one scene per difficulty, one JSON object on stdout
    assist demo --full                # all of it through the services
"""

from __future__ import annotations

import argparse
import contextlib
import json
import logging
import os
import sys
import time
from datetime import datetime
from pathlib import Path

from cli.args import arbitration, integer
from cli.progress import progress_bar

log = logging.getLogger("assist")
NAME = "demo"
LEARNING_EPISODES = 5  # per learner: a store with versions to score, in under a minute
HELP = "run the simulated study of assistance and print its figures"
DESCRIPTION = (
    "Simulated users of every strategy steer a headless PyBullet Panda on easy and hard "
    "tasks under every arbitration mode, with right and wrong predictions; with --p-scenes "
    "N, the straight-line and the optimised P are then compared on tasks with an obstacle in "
    "the way. By default the study runs in worker processes, and a segment of it runs again "
    "with each simulated user a Zenoh client of robot and assist services started for the "
    "run (never your running ones), which must give the same episodes; --full runs all of it "
    "through the services. Then simulated users (--learners) teach a goal-learner of the "
    "run's own in wall scenes, and its store (demos, feedback, model versions) is kept as "
    "assist.db for `assist eval`. Prints a table (or --json); writes PNG plots and demo.json "
    "into a folder of the run's own under --out, which OUT/latest points at once it is done."
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--quick", action="store_true", help="one scene per difficulty")
    parser.add_argument("--seed", type=integer(0), default=0, help="study seed (default 0)")
    parser.add_argument("--scenes", type=integer(1), help="scenes per difficulty (default 12)")
    parser.add_argument(
        "--workers", type=integer(1), default=2, help="worker processes in process (2)"
    )
    parser.add_argument(
        "--modes",
        type=lambda text: tuple(arbitration(m) for m in text.split(",")),
        help="comma-separated arbitration modes: named ones, ramp:LOW:HIGH:ALPHA_MAX or "
        "hindsight[:GAIN] (default none,timid,aggressive)",
    )
    parser.add_argument(
        "--p-scenes",
        type=integer(0),
        help="scenes of each kind (the study's hard ones, wall) on which the straight-line "
        "and the optimised P are compared (default 0: not compared; 2 takes about 20 s)",
    )
    where = parser.add_mutually_exclusive_group()
    where.add_argument(
        "--full", action="store_true", help="run the whole study through the services"
    )
    where.add_argument(
        "--in-process", action="store_true", help="run it in process only, no services"
    )
    where.add_argument(
        "--gui",
        action="store_true",
        help="watch one scene per difficulty in a PyBullet window, in real time (needs a display)",
    )
    parser.add_argument(
        "--check",
        type=integer(0),
        default=1,
        help="simulated users of each difficulty's first scene run again through the "
        "services, which must give the same episodes (default 1; 0: none)",
    )
    parser.add_argument(
        "--sessions", type=integer(1), default=8, help="sessions at once through the services (8)"
    )
    parser.add_argument(
        "--learners",
        type=integer(0, 16),
        default=4,
        help="simulated users who then teach the goal-learner in wall scenes, one per "
        "strategy in turn, leaving the run's store (assist.db) for `assist eval` (4; 0: none)",
    )
    parser.add_argument(
        "--learning-episodes",
        type=integer(1),
        help="episodes per such user (default 5)",
    )
    parser.add_argument(
        "--out", default="out/demo", help="where each run gets its folder (default out/demo)"
    )
    parser.add_argument("--name", help="the run's folder under --out (default: a timestamp)")
    parser.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")


def _config(args: argparse.Namespace):
    from sim.study import StudyConfig

    scenes = args.scenes if args.scenes is not None else (1 if args.quick else 12)
    config = StudyConfig(
        seed=args.seed,
        scenes=1 if args.gui else scenes,
        modes=args.modes or StudyConfig.modes,
        workers=1 if args.gui else args.workers,
        gui=args.gui,
    )
    p_scenes = 0 if args.gui else (args.p_scenes or 0)
    return config, p_scenes


def _run_folder(args: argparse.Namespace) -> Path:
    """OUT/NAME (a timestamp unless --name), made for this run; OUT/latest points at it only
    once the run has completed (`_completed`)."""
    base = Path(args.out)
    name = args.name or datetime.now().strftime("%Y%m%d-%H%M%S")
    if Path(name).name != name or name in ("", ".", "..", "latest"):
        raise ValueError(f"--name {name!r}: give a plain folder name, not 'latest'")
    if args.name is None:  # two runs in one second get a folder each
        stamp, n = name, 1
        while (base / name).exists():
            n += 1
            name = f"{stamp}-{n}"
    folder = base / name
    folder.mkdir(parents=True, exist_ok=True)
    from sim.report import FIGURES

    for old in ("demo.json", "services.log", "learning.log", *FIGURES.values()):  # a last run's
        (folder / old).unlink(missing_ok=True)
    return folder


def _completed(folder: Path) -> None:
    """OUT/latest now points at this run (a `latest` that is a real folder is left alone)."""
    latest = folder.parent / "latest"
    if latest.is_symlink() or not latest.exists():
        fresh = folder.parent / f".latest-{os.getpid()}"
        fresh.unlink(missing_ok=True)
        fresh.symlink_to(folder.name, target_is_directory=True)
        fresh.replace(latest)  # at once: never a moment without a latest


def _interrupted(folder: Path) -> Path:
    """An interrupted run's folder, renamed NAME-interrupted (latest stays where it was)."""
    target, n = folder.with_name(f"{folder.name}-interrupted"), 1
    while target.exists():
        n += 1
        target = folder.with_name(f"{folder.name}-interrupted-{n}")
    folder.rename(target)
    return target


def run(args: argparse.Namespace) -> int:
    if args.gui and not os.environ.get("DISPLAY"):
        print("assist demo: --gui needs a display (DISPLAY is not set)", file=sys.stderr)
        return 2
    config, p_scenes = _config(args)
    out = _run_folder(args)
    try:
        code = _run_in(args, config, p_scenes, out)
    except KeyboardInterrupt:
        print(f"assist demo: interrupted; what it wrote is in {_interrupted(out)}", file=sys.stderr)
        return 130
    _completed(out)
    return code


def _run_in(args: argparse.Namespace, config, p_scenes: int, out: Path) -> int:
    """The run's parts, writing into `out`; its exit code."""
    started = time.perf_counter()
    timings: dict[str, float] = {}
    log.info("demo start seed=%s episodes=%s out=%s", config.seed, config.episodes, out)
    check = None
    if args.full:
        with _services(args, out) as runner:
            result, p_records = _study(args, config, runner, p_scenes, timings)
    else:
        from sim.study import InProcessRunner

        runner = InProcessRunner(args.workers, gui=args.gui)
        result, p_records = _study(args, config, runner, p_scenes, timings)
        if args.check and not (args.in_process or args.gui):
            with _timed(timings, "services_check"):
                check = _check(args, config, p_scenes, result.records + p_records, out)
    learning = None
    if args.learners and not (args.in_process or args.gui):
        with _timed(timings, "learning"):
            learning = _learning(args, out)
    _report(args, result, p_records, p_scenes, check, out, started, learning, timings)
    return 1 if check is not None and check["different"] else 0


@contextlib.contextmanager
def _timed(timings: dict[str, float], part: str):
    """How long a part of the run took, in seconds, as `timings[part]`."""
    started = time.perf_counter()
    try:
        yield
    finally:
        timings[part] = round(time.perf_counter() - started, 1)


def _study(args: argparse.Namespace, config, runner, p_scenes: int, timings: dict[str, float]):
    """The study's records, then (`p_scenes`) the P comparison's."""
    from sim.study import policy_plans, run_policies, run_study

    with (
        _timed(timings, "study"),
        progress_bar(config.episodes, args.no_progress, "episode", "simulated study") as bar,
    ):
        result = run_study(config, runner, on_progress=bar.update)
    if not p_scenes:
        return result, []
    episodes = len(policy_plans(p_scenes, args.seed))  # one episode per session
    with (
        _timed(timings, "p_comparison"),
        progress_bar(episodes, args.no_progress, "episode", "P: straight vs optimised") as bar,
    ):
        return result, run_policies(p_scenes, runner, args.seed, on_progress=bar.update)


def _check(args: argparse.Namespace, config, p_scenes: int, reference: list, out: Path):
    """The segment again through the services: the same episodes, or what differed."""
    from sim.study import check_plans, collect, compare_records

    plans = check_plans(config, args.check, p_scenes)
    episodes = sum(len(p.cells) for p in plans)
    with (
        _services(args, out) as services,
        progress_bar(episodes, args.no_progress, "episode", "through the services") as bar,
    ):
        records, _ = collect(services.run(plans), bar.update)
    return {"sessions": len(plans), **compare_records(reference, records)}


@contextlib.contextmanager
def _services(args: argparse.Namespace, out: Path):
    """The robot and assist services on free loopback ports for this run (no goal-learner:
    the study measures assistance under the default weights), and a runner over them."""
    import zenoh

    from clients.simulated import ServicesRunner
    from services.bus import zenoh_config
    from services.registry import SESSION_SERVICES
    from services.supervisor import Supervisor

    supervisor = Supervisor.on_free_ports(
        SESSION_SERVICES, log_path=out / "services.log", verbose=args.verbose
    )
    supervisor.start()
    try:
        supervisor.wait_ready()
        with zenoh.open(zenoh_config(connect=supervisor.client_endpoints())) as zsession:
            yield ServicesRunner(zsession, args.sessions)
    finally:
        supervisor.stop()


def _learning(args: argparse.Namespace, out: Path) -> dict:
    """Simulated users teaching the goal-learner through every service, its store kept in
    the run's folder: what `assist eval` reads afterwards."""
    import zenoh

    from clients.simulated import simulate_users
    from protocols.messages import GOAL_WEIGHTS, SessionOptions
    from services.bus import zenoh_config
    from services.store import Store
    from services.supervisor import Supervisor

    db = out / "assist.db"
    for stale in (db, Path(f"{db}-wal"), Path(f"{db}-shm")):  # a rerun under the same --name
        stale.unlink(missing_ok=True)
    episodes = args.learning_episodes or LEARNING_EPISODES
    options = SessionOptions(difficulty="wall", arbitration="timid", clock="sim")
    supervisor = Supervisor.on_free_ports(
        extra={"goal-learner": ["--db", str(db)]},
        log_path=out / "learning.log",
        verbose=args.verbose,
    )
    total = args.learners * episodes
    with (
        supervisor,
        progress_bar(total, args.no_progress, "episode", "teaching the goal-learner") as bar,
    ):
        supervisor.wait_ready()
        with zenoh.open(zenoh_config(connect=supervisor.client_endpoints())) as zsession:
            results = simulate_users(
                zsession,
                args.learners,
                episodes,
                options,
                args.seed,
                on_episode=lambda *_: bar.update(1),
            )
    with Store(db) as store:
        users = store.users()
        versions = sum(len(store.history(u, GOAL_WEIGHTS)) for u in users)
        demos = sum(len(store.demos(u)) for u in users)
    return {
        "store": str(db),
        "users": len(users),
        "episodes": len(results),
        "success_rate": sum(r.success for _, r in results) / max(1, len(results)),
        "demos": demos,
        "versions": versions,
    }


def _report(
    args,
    result,
    p_records,
    p_scenes,
    check,
    out: Path,
    started: float,
    learning: dict | None,
    timings: dict[str, float],
) -> None:
    from sim.report import format_check, format_p_comparison, format_table, plots
    from sim.study import limit_figures, summarize, summarize_policies, targets

    summary = summarize(result)
    if p_scenes:
        summary["p_comparison"] = summarize_policies(p_records, p_scenes)
        summary["limits"] = limit_figures([*result.records, *p_records])
        summary["targets"] = targets(summary)
    if check is not None:
        summary["services_check"] = check
    if learning is not None:
        summary["learning"] = learning
    summary["out"] = str(out)
    summary["plots"] = plots(summary, result, out)
    summary["timings"] = {f"{part}_s": seconds for part, seconds in timings.items()}
    summary["elapsed_s"] = time.perf_counter() - started
    (out / "demo.json").write_text(json.dumps(summary, indent=2))
    if args.json:
        print(json.dumps(summary))
        return
    print(format_table(summary))
    if p_scenes:
        print(format_p_comparison(summary["p_comparison"]))
    else:
        print("\nthe straight-line and the optimised P: `assist demo --p-scenes 2` compares them")
    if check is not None:
        print(format_check(check))
    if learning is not None:
        print(
            f"\nthe goal-learner learned from {learning['users']} simulated users "
            f"({learning['demos']} demos, {learning['versions']} model versions); its store: "
            f"{learning['store']}\n  score its versions: assist eval --db {learning['store']}"
        )
    print(f"\nplots: {', '.join(summary['plots'].values())}")
    parts = ", ".join(f"{part[:-2]} {s:.0f} s" for part, s in summary["timings"].items())
    print(f"figures: {out / 'demo.json'}  ({summary['elapsed_s']:.0f} s: {parts})")
