"""The `assist` command line.

assist demo                   # the simulated study through the services, table + plots
assist demo --quick --json    # a small run, one JSON object on stdout
assist up                     # robot, assist, goal-learner on loopback peers, until Ctrl-C
assist status                 # which services are alive, and their counters
assist simulate --users 2     # simulated users as Zenoh clients of running services
assist drive --user alice     # teleoperate from the keyboard, with live belief bars
assist router                 # a Zenoh router (for services and clients in client mode)
assist serve robot            # one service in the foreground (assist up runs them all)
assist models list            # every user's current model in the store
assist bench tick --json      # one assistance tick: p50/p99 and length ratio
assist bench learning         # learning curves of simulated users, and a PNG of them
assist bench trajopt          # CHOMP against RRT-Connect: success, times, repeatability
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

from services.zconfig import add_zenoh_flags

log = logging.getLogger("assist")


def _demo(args: argparse.Namespace) -> int:
    from sim.study import StudyConfig, run_study, summarize

    scenes = args.scenes if args.scenes is not None else (1 if args.quick else 12)
    default_p = 0 if args.quick else 4
    modes = tuple(args.modes.split(",")) if args.modes else ("none", "timid", "aggressive")
    if args.gui and not os.environ.get("DISPLAY"):
        print("assist demo: --gui needs a display (DISPLAY is not set)", file=sys.stderr)
        return 2
    try:
        config = StudyConfig(
            seed=args.seed,
            scenes=1 if args.gui else scenes,
            modes=modes,
            workers=1 if args.gui else args.workers,
            gui=args.gui,
        )
    except ValueError as exc:
        print(f"assist demo: {exc}", file=sys.stderr)
        return 2
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    started = time.perf_counter()
    log.info("demo start seed=%s scenes=%s episodes=%s", config.seed, scenes, config.episodes)
    p_scenes = 0 if args.gui else (args.p_scenes if args.p_scenes is not None else default_p)
    progress = _progress_bar(config.episodes, args.no_progress)
    try:
        if args.in_process or args.gui:
            result = run_study(config, on_progress=progress.update)
            comparison = _compare_in_process(args, p_scenes) if p_scenes else None
        else:
            result, comparison = _study_over_services(args, config, out, progress, p_scenes)
    finally:
        progress.close()
    summary = summarize(result)
    if comparison is not None:
        summary["p_comparison"] = comparison
    summary["elapsed_s"] = time.perf_counter() - started
    summary["plots"] = _plots(summary, result, out)
    (out / "demo.json").write_text(json.dumps(summary, indent=2))
    if args.json:
        print(json.dumps(summary))
    else:
        from services.report import format_p_comparison, format_table

        print(format_table(summary))
        if "p_comparison" in summary:
            print(format_p_comparison(summary["p_comparison"]))
        print(f"\nplots: {', '.join(summary['plots'].values())}")
        print(f"figures: {out / 'demo.json'}  ({summary['elapsed_s']:.0f} s)")
    return 0


def _p_bar(args: argparse.Namespace, p_scenes: int):
    from sim.study import P_DIFFICULTIES, P_MODES
    from sim.users import STRATEGIES

    episodes = p_scenes * len(P_DIFFICULTIES) * len(STRATEGIES) * len(P_MODES)
    return _progress_bar(episodes, args.no_progress, "episode", "P: straight vs optimised")


def _compare_in_process(args: argparse.Namespace, p_scenes: int) -> dict:
    from sim.study import compare_predictions

    bar = _p_bar(args, p_scenes)
    try:
        return compare_predictions(
            p_scenes, seed=args.seed, workers=args.workers, on_progress=bar.update
        )
    finally:
        bar.close()


def _study_over_services(args: argparse.Namespace, config, out: Path, progress, p_scenes: int):
    """The study with every simulated user a Zenoh client, then (`p_scenes` > 0) the two P
    side by side; services found running are used, otherwise they are started for the run
    (on free loopback ports) and stopped after. Returns (study result, P comparison)."""
    import zenoh

    from services.simulate import compare_predictions_over_services, run_study_over_services
    from services.up import ASSISTANCE, Supervisor, alive_services
    from services.zconfig import DEFAULT_CONNECT, zenoh_config

    supervisor = None
    with zenoh.open(zenoh_config(args, connect=DEFAULT_CONNECT)) as probe:
        time.sleep(0.2)
        alive = alive_services(probe, timeout=0.5)
    try:
        if all(name in alive for name in ASSISTANCE):
            config_z = zenoh_config(args, connect=DEFAULT_CONNECT)
            log.info("demo uses the running services")
        else:
            # the study measures assistance with default weights: no learner in its run
            supervisor = Supervisor.on_free_ports(
                ASSISTANCE, log_path=out / "services.log", verbose=args.verbose
            )
            supervisor.start()
            supervisor.wait_ready()
            config_z = zenoh_config(connect=supervisor.client_endpoints())
        with zenoh.open(config_z) as session:
            result = run_study_over_services(
                session, config, concurrency=args.sessions, on_progress=progress.update
            )
            if not p_scenes:
                return result, None
            progress.close()
            bar = _p_bar(args, p_scenes)
            try:
                comparison = compare_predictions_over_services(
                    session, p_scenes, args.seed, args.sessions, on_progress=bar.update
                )
            finally:
                bar.close()
            return result, comparison
    finally:
        if supervisor is not None:
            supervisor.stop()


def _plots(summary: dict, result, out: Path) -> dict:
    from services.report import plot_completion_times, plot_p_comparison, plot_prediction_trace

    plots = {"fig2_completion_time": str(plot_completion_times(summary, out / "fig2_time.png"))}
    if result.trace is not None:
        path = plot_prediction_trace(result.trace, out / "fig3_prediction.png")
        plots["fig3_prediction"] = str(path)
    if "p_comparison" in summary:
        path = plot_p_comparison(summary["p_comparison"], out / "p_comparison.png")
        plots["p_comparison"] = str(path)
    return plots


class _NoProgress:
    def update(self, n: int) -> None:
        pass

    def close(self) -> None:
        pass


def _add_prediction_flag(parser: argparse.ArgumentParser) -> None:
    from protocols.messages import PREDICTIONS

    parser.add_argument(
        "--prediction",
        choices=PREDICTIONS,
        default="straight",
        help="the robot's P: the straight line to the predicted goal, or the next step "
        "along the trajectory optimiser's path to it (default straight)",
    )


def _progress_bar(total: int, disabled: bool, unit: str = "episode", desc: str = "simulated study"):
    if disabled:
        return _NoProgress()
    from tqdm import tqdm

    return tqdm(total=total, unit=unit, desc=desc, file=sys.stderr)


def _bench(args: argparse.Namespace) -> int:
    if args.name == "tick":
        from bench.tick import run

        figures = run()
    elif args.name == "latency":
        from bench.latency import run

        figures = run(inputs=args.inputs, verbose=args.verbose)
    elif args.name == "learning":
        return _bench_learning(args)
    elif args.name == "trajopt":
        return _bench_trajopt(args)
    else:
        from bench.load import run

        def show(point: dict) -> None:
            if not args.json:
                print(
                    f"{point['sessions']:>3} sessions  p50 {point['p50_ms']:.2f} ms  "
                    f"p99 {point['p99_ms']:.2f} ms  lost {point['lost']}  "
                    f"{'held' if point['held'] else 'NOT held'}",
                    file=sys.stderr,
                    flush=True,
                )

        figures = run(
            seconds=args.seconds,
            step=args.step,
            max_sessions=args.max_sessions,
            verbose=args.verbose,
            on_point=show,
        )
    if args.json:
        print(json.dumps(figures))
    else:
        for key, value in figures.items():
            if key == "curve":
                continue
            print(f"{key:<24} {value:.3f}" if isinstance(value, float) else f"{key:<24} {value}")
    return 0


def _bench_learning(args: argparse.Namespace) -> int:
    from bench.learning import LearningConfig, plot, run
    from sim.users import STRATEGIES

    config = LearningConfig(
        users=args.users,
        demos=args.demos,
        held_out=args.held_out,
        seed=args.seed,
        workers=args.workers,
        scenes=args.scenes,
    )
    bar = _progress_bar(2 * len(STRATEGIES) * config.users, args.json, "user", "learning")
    try:
        figures, _ = run(config, progress=bar)
    finally:
        bar.close()
    target = "learning.png" if args.plot is None else args.plot
    if target:
        plot(figures, target)
        figures["plot"] = target
    if args.json:
        print(json.dumps(figures))
        return 0
    print(
        f"{'strategy':<8} {'default':>8} {'oracle':>8} "
        + " ".join(
            f"{'after ' + k:>8}" for k in next(iter(figures["strategies"].values()))["after"]
        )
    )
    for name, row in figures["strategies"].items():
        after = " ".join(f"{v:>8.3f}" for v in row["after"].values())
        print(f"{name:<8} {row['default']:>8.3f} {row['oracle']:>8.3f} {after}")
    for key in ("update_ms_p50", "store_write_ms_p50", "demo_write_ms_p50"):
        print(f"{key:<24} {figures[key]}")
    if "corrupted" in figures:
        print("corrupted", json.dumps(figures["corrupted"]))
    if target:
        print(f"plot: {target}")
    return 0


def _bench_trajopt(args: argparse.Namespace) -> int:
    from bench.trajopt import plot, run

    bar = _progress_bar(args.trajopt_scenes, args.json, "scene", "trajopt")
    try:
        figures, paths = run(scenes=args.trajopt_scenes, repeats=args.repeats, progress=bar)
    finally:
        bar.close()
    target = "trajopt.png" if args.plot is None else args.plot
    if target:
        plot(paths, target)
        figures["plot"] = target
    if args.json:
        print(json.dumps(figures))
    else:
        for key, value in figures.items():
            print(f"{key:<28} {value:.3f}" if isinstance(value, float) else f"{key:<28} {value}")
    return 0


def _serve(args: argparse.Namespace) -> int:
    from services.up import install_stop_signals
    from services.zconfig import ASSIST_ENDPOINT, LEARNER_ENDPOINT, ROBOT_ENDPOINT, zenoh_config

    install_stop_signals()
    listen = {"robot": ROBOT_ENDPOINT, "assist": ASSIST_ENDPOINT, "goal-learner": LEARNER_ENDPOINT}[
        args.service
    ]
    config = zenoh_config(args, listen=[listen])
    with contextlib.suppress(KeyboardInterrupt):
        if args.service == "robot":
            from services.robot import serve

            serve(config, users=args.users)
        elif args.service == "assist":
            from services.assist import serve

            serve(config)
        else:
            from services.learner import serve

            serve(config, db=args.db)
    return 0


def _up(args: argparse.Namespace) -> int:
    from services.up import SERVICES, Supervisor, install_stop_signals
    from services.zconfig import (
        ASSIST_ENDPOINT,
        LEARNER_ENDPOINT,
        ROBOT_ENDPOINT,
        flags_from_args,
    )

    install_stop_signals()
    listen = list(args.listen) or [ROBOT_ENDPOINT, ASSIST_ENDPOINT, LEARNER_ENDPOINT]
    while len(listen) < len(SERVICES):
        host, _, port = listen[-1].rpartition(":")
        listen.append(f"{host}:{int(port) + 1}")
    supervisor = Supervisor(
        endpoints=dict(zip(SERVICES, listen, strict=False)),
        flags=flags_from_args(args),
        mode=args.mode or "peer",
        connect=list(args.connect),
        restart=not args.no_restart,
        verbose=args.verbose,
        extra={"goal-learner": ["--db", args.db]} if args.db else {},
    )
    supervisor.start()
    try:
        supervisor.wait_ready(timeout=args.timeout)
        for name, proc in supervisor.procs.items():
            where = supervisor.endpoints.get(name) if supervisor.mode != "client" else "client"
            print(f"{name:<7} pid {proc.pid:<8} {where}", flush=True)
        connect = " ".join(f"-e {e}" for e in supervisor.client_endpoints())
        print(f"ready: connect clients with {connect}  (Ctrl-C stops all)", flush=True)
        while True:
            time.sleep(0.5)
    except KeyboardInterrupt:
        print("assist up: stopping", file=sys.stderr, flush=True)
    except (TimeoutError, RuntimeError) as exc:
        print(f"assist up: {exc}", file=sys.stderr)
        return 1
    finally:
        supervisor.stop()
    return 0


def _router(args: argparse.Namespace) -> int:
    import zenoh

    from services.up import install_stop_signals
    from services.zconfig import ROUTER_ENDPOINT, zenoh_config

    install_stop_signals()
    config = zenoh_config(args, listen=[ROUTER_ENDPOINT], mode="router")
    try:
        with zenoh.open(config):
            where = ", ".join(args.listen or [ROUTER_ENDPOINT])
            print(f"router listening on {where} (Ctrl-C stops)", flush=True)
            while True:
                time.sleep(0.5)
    except KeyboardInterrupt:
        pass
    return 0


def _status(args: argparse.Namespace) -> int:
    import zenoh

    from protocols import keys
    from protocols.schema import loads
    from services.up import alive_services
    from services.zconfig import DEFAULT_CONNECT, zenoh_config

    config = zenoh_config(args, connect=DEFAULT_CONNECT)
    with zenoh.open(config) as session:
        time.sleep(0.2)  # let the connections come up
        alive = alive_services(session, timeout=args.timeout)
        report = {}
        for service in sorted(alive):
            stats = None
            for reply in session.get(keys.stats_key(service), timeout=args.timeout):
                if reply.ok is not None:
                    stats = loads(reply.ok.payload.to_bytes())
            report[service] = {"instances": sorted(alive[service]), "stats": stats}
    if args.json:
        print(json.dumps(report))
    elif not report:
        print("no service is alive (are they running? try `assist up`)")
        return 1
    else:
        for service, entry in report.items():
            stats = entry["stats"] or {}
            sessions = stats.get("sessions", [])
            counters = ", ".join(f"{k}={v}" for k, v in sorted(stats.get("counters", {}).items()))
            print(f"{service:<7} {', '.join(entry['instances'])}")
            print(f"        sessions: {len(sessions)} {' '.join(sessions)}")
            print(f"        counters: {counters or '-'}")
    return 0


def _simulate(args: argparse.Namespace) -> int:
    import zenoh

    from services.client import wait_for_services
    from services.simulate import simulate_users
    from services.zconfig import DEFAULT_CONNECT, zenoh_config

    results = []

    def report(user: str, outcome) -> None:
        results.append((user, outcome))
        if not args.json:
            demo = outcome.demo
            print(
                f"{user:<24} episode {demo['episode']}  goal {outcome.spec.goal}  "
                f"{'success' if outcome.success else 'failure':<8} {outcome.time_s:6.2f} s  "
                f"right {outcome.frac_correct:4.0%}  settled at {outcome.settled_at:4.2f}",
                flush=True,
            )

    with zenoh.open(zenoh_config(args, connect=DEFAULT_CONNECT)) as session:
        wait_for_services(session, timeout=args.timeout)
        simulate_users(
            session,
            args.users,
            args.episodes,
            args.difficulty,
            args.arbitration,
            args.clock,
            args.seed,
            args.strategy,
            on_episode=report,
            prediction=args.prediction,
        )
    summary = {
        "episodes": len(results),
        "success_rate": sum(o.success for _, o in results) / max(1, len(results)),
        "time_s": sum(o.time_s for _, o in results) / max(1, len(results)),
        "frac_correct": sum(o.frac_correct for _, o in results) / max(1, len(results)),
    }
    if args.json:
        print(json.dumps(summary))
    else:
        print(
            f"{summary['episodes']} episodes: success {summary['success_rate']:.0%}, "
            f"mean time {summary['time_s']:.2f} s, prediction right {summary['frac_correct']:.0%}"
        )
    return 0


def _drive(args: argparse.Namespace) -> int:
    import zenoh

    from services.client import SessionClient, wait_for_services
    from services.drive import run
    from services.zconfig import DEFAULT_CONNECT, zenoh_config

    if not sys.stdin.isatty():
        print("assist drive: needs a terminal (stdin is not a TTY)", file=sys.stderr)
        return 2
    with zenoh.open(zenoh_config(args, connect=DEFAULT_CONNECT)) as session:
        wait_for_services(session, timeout=args.timeout)
        client = SessionClient.start(
            session,
            args.user,
            seed=args.seed,
            difficulty=args.difficulty,
            arbitration=args.arbitration,
            clock="real",
            prediction=args.prediction,
        )
        try:
            run(client)
        finally:
            client.end()
            client.close()
    return 0


def _models(args: argparse.Namespace) -> int:
    from services.store import Store, StoreError

    try:
        with Store(args.db) as store:
            if args.action == "list":
                rows = store.current_models()
                if args.json:
                    print(json.dumps(rows))
                elif not rows:
                    print(f"no models stored yet in {store.path}")
                for row in [] if args.json else rows:
                    print(
                        f"{row['user']:<24} {row['kind']:<16} v{row['version']:<4} "
                        f"{row['created_at']}  {_metrics_line(row['metrics'])}"
                    )
                return 0
            if args.action == "show":
                print(json.dumps(store.model(args.user, args.kind, args.version), indent=2))
            elif args.action == "history":
                rows = store.history(args.user, args.kind)
                if args.json:
                    print(json.dumps(rows))
                for row in [] if args.json else rows:
                    mark = "*" if row["current"] else " "
                    print(
                        f"{mark} {row['kind']:<16} v{row['version']:<4} {row['created_at']}  "
                        f"{_metrics_line(row['metrics'])}"
                    )
            elif args.action == "rollback":
                row = store.rollback(args.user, args.kind, args.version)
                print(f"{args.user}: {row['kind']} v{row['version']} is current again")
            else:
                text = json.dumps(store.export(args.user), indent=2)
                if args.out:
                    Path(args.out).write_text(text)
                    print(f"wrote {args.out}")
                else:
                    print(text)
    except StoreError as exc:
        print(f"assist models: {exc}", file=sys.stderr)
        return 1
    return 0


def _metrics_line(metrics: dict) -> str:
    return " ".join(
        f"{k}={v:.3g}" if isinstance(v, float) else f"{k}={v}" for k, v in sorted(metrics.items())
    )


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="assist",
        description="Assistive teleoperation with interactive learning (policy blending, "
        "goal prediction, simulated users in PyBullet).",
    )
    parser.add_argument("-v", "--verbose", action="store_true", help="log one line per event")
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    demo = commands.add_parser(
        "demo",
        help="run the simulated study of assistance and print its figures",
        description="Simulated users of every strategy steer a headless PyBullet Panda on "
        "easy and hard tasks under every arbitration mode, with right and wrong "
        "predictions. Each simulated user is a Zenoh client of the robot and assist "
        "services (started for the run unless they are running), on the simulated clock. "
        "Prints a table (or --json), writes PNG plots and demo.json.",
    )
    demo.add_argument("--quick", action="store_true", help="one scene per difficulty (~20 s)")
    demo.add_argument("--seed", type=int, default=0, help="study seed (default 0)")
    demo.add_argument("--scenes", type=int, help="scenes per difficulty (default 12)")
    demo.add_argument(
        "--workers", type=int, default=2, help="worker processes with --in-process (default 2)"
    )
    demo.add_argument(
        "--modes", help="comma-separated arbitration modes (default none,timid,aggressive)"
    )
    demo.add_argument("--out", default="out/demo", help="folder for plots (default out/demo)")
    demo.add_argument(
        "--gui",
        action="store_true",
        help="watch one scene per difficulty in a PyBullet window, in real time (needs a display)",
    )
    demo.add_argument(
        "--sessions", type=int, default=8, help="simulated users' sessions at once (default 8)"
    )
    demo.add_argument(
        "--in-process",
        action="store_true",
        help="run the study in worker processes without the services (the issue-2 path)",
    )
    demo.add_argument(
        "--p-scenes",
        type=int,
        help="scenes of each kind (the study's hard ones, wall) on which the straight-line "
        "and the optimised P are compared, through the services unless --in-process "
        "(default 4, 0 with --quick)",
    )
    demo.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    demo.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    add_zenoh_flags(demo)
    demo.set_defaults(run=_demo)

    serve = commands.add_parser(
        "serve",
        help="run one service in the foreground",
        description="Run one service (robot, assist or goal-learner) in this process until "
        "Ctrl-C (`assist up` starts them all). Listens on loopback by default.",
    )
    serve.add_argument("service", choices=["robot", "assist", "goal-learner"], help="which service")
    serve.add_argument("--db", help="goal-learner: the store's SQLite file (else $ASSIST_DB)")
    serve.add_argument(
        "--users",
        default="*",
        help="robot: whose sessions to serve, a Zenoh key chunk (default *, all; 'a$*' "
        "users whose names start with a), so several robot services can share the users",
    )
    add_zenoh_flags(serve)
    serve.set_defaults(run=_serve)

    up = commands.add_parser(
        "up",
        help="start every service, each its own process, until Ctrl-C",
        description="Start the robot, assist and goal-learner services as processes on "
        "loopback peers (no router needed), wait until all are live, print where they "
        "listen. Ctrl-C stops all of them. -l gives the services' endpoints in order "
        "(robot, assist, goal-learner); "
        "a missing one takes the next port. A service that dies is restarted.",
    )
    add_zenoh_flags(up)
    up.add_argument("--timeout", type=float, default=60.0, help="seconds to wait for liveness")
    up.add_argument("--no-restart", action="store_true", help="do not restart a dead service")
    up.add_argument("--db", help="the goal-learner's SQLite file (else $ASSIST_DB)")
    up.set_defaults(run=_up)

    router = commands.add_parser(
        "router",
        help="run a Zenoh router (a Python session in router mode)",
        description="Route between services and clients in client mode, or between hosts. "
        "Listens on tcp/127.0.0.1:7447 unless -l says otherwise.",
    )
    add_zenoh_flags(router)
    router.set_defaults(run=_router)

    status = commands.add_parser(
        "status",
        help="list the live services and their counters",
        description="Ask the liveliness tokens which services are alive, and each "
        "service's stats queryable for its sessions and counters.",
    )
    add_zenoh_flags(status)
    status.add_argument("--timeout", type=float, default=1.0, help="seconds to wait (1)")
    status.add_argument("--json", action="store_true", help="print one JSON object")
    status.set_defaults(run=_status)

    simulate = commands.add_parser(
        "simulate",
        help="run simulated users as Zenoh clients of running services",
        description="Simulated users (direct, axis, over, around in turn) each start a "
        "session on the running services and reach for goals drawn at random. The "
        "simulated clock (default) runs faster than real time; --clock real runs as a "
        "person would, at 100 Hz.",
    )
    simulate.add_argument("--users", type=int, default=2, help="users at once (default 2)")
    simulate.add_argument("--episodes", type=int, default=2, help="episodes per user (2)")
    simulate.add_argument("--difficulty", choices=["easy", "hard", "wall"], default="easy")
    simulate.add_argument(
        "--arbitration",
        default="timid",
        help="none, timid, aggressive, or ramp:LOW:HIGH:ALPHA_MAX (default timid)",
    )
    simulate.add_argument(
        "--strategy",
        choices=["direct", "axis", "over", "around"],
        help="one strategy for every user (default: in turn)",
    )
    simulate.add_argument("--clock", choices=["sim", "real"], default="sim")
    _add_prediction_flag(simulate)
    simulate.add_argument("--seed", type=int, default=0, help="seed of scenes and users")
    simulate.add_argument(
        "--timeout", type=float, default=10.0, help="seconds to wait for the services (10)"
    )
    simulate.add_argument("--json", action="store_true", help="print one JSON summary")
    add_zenoh_flags(simulate)
    simulate.set_defaults(run=_simulate)

    drive = commands.add_parser(
        "drive",
        help="teleoperate from the keyboard, with live belief bars",
        description="Start a session for USER on the running services and steer the arm "
        "from the keyboard (w/s a/d r/f move, j/l i/k u/o turn, space closes the gripper, "
        "n next episode, q quit), watching the robot's belief over the goals.",
    )
    drive.add_argument("--user", required=True, help="your user name (letters, digits, _.-)")
    drive.add_argument("--difficulty", choices=["easy", "hard", "wall"], default="easy")
    drive.add_argument("--arbitration", default="timid", help="none, timid, aggressive, ramp:...")
    drive.add_argument("--seed", type=int, default=0, help="scene seed (default 0)")
    _add_prediction_flag(drive)
    drive.add_argument(
        "--timeout", type=float, default=10.0, help="seconds to wait for the services (10)"
    )
    add_zenoh_flags(drive)
    drive.set_defaults(run=_drive)

    models = commands.add_parser(
        "models",
        help="inspect and manage the stored per-user models",
        description="Every user's model versions in the store (SQLite). The file: --db, "
        "else $ASSIST_DB, else ~/.local/share/assist/assist.db.",
    )
    models.add_argument("--db", help="the store's SQLite file")
    actions = models.add_subparsers(dest="action", required=True, metavar="ACTION")
    listing = actions.add_parser(
        "list",
        help="every user's current models",
        description="One line per user and model kind: the current "
        "version, when it was made, its metrics at fit time.",
    )
    listing.add_argument("--json", action="store_true", help="print JSON")
    show = actions.add_parser(
        "show",
        help="one model version, whole",
        description="The current version of USER's model, or --version.",
    )
    history = actions.add_parser(
        "history",
        help="every version of a user's models",
        description="Every version, oldest first; * marks the current.",
    )
    history.add_argument("--json", action="store_true", help="print JSON")
    rollback = actions.add_parser(
        "rollback",
        help="make an earlier version current again",
        description="The later versions stay in the history.",
    )
    export = actions.add_parser(
        "export",
        help="everything stored for a user, as JSON",
        description="Sessions, model versions and demos of USER.",
    )
    export.add_argument("--out", help="write to this file instead of stdout")
    for sub in (show, history, rollback, export):
        sub.add_argument("user", help="the user's name")
    for sub in (show, history, rollback):
        sub.add_argument("--kind", default="goal-weights", help="model kind (goal-weights)")
    show.add_argument("--version", type=int, help="a version (default: the current one)")
    rollback.add_argument("version", type=int, help="the version to make current")
    for sub in (listing, show, history, rollback, export):
        sub.add_argument("--db", default=argparse.SUPPRESS, help="the store's SQLite file")
    for sub in (show, history, rollback, export):
        sub.set_defaults(json=False)
    models.set_defaults(run=_models)

    bench = commands.add_parser(
        "bench",
        help="run a benchmark and print its figures",
        description="Benchmarks print figures measured here and now; compare ratios, "
        "not absolute times, across machines.",
    )
    bench.add_argument(
        "name",
        choices=["tick", "latency", "load", "learning", "trajopt"],
        help="tick: one predict+arbitrate+blend tick; latency: input to command accepted in "
        "the robot, peer and router, and with each P; load: sessions held at 100 Hz within "
        "5 ms p99; "
        "learning: held-out prediction of simulated users after 0-10 demos, against the "
        "default and the true weights; trajopt: CHOMP against RRT-Connect on wall scenes",
    )
    bench.add_argument("--inputs", type=int, default=3000, help="latency: inputs per mode")
    bench.add_argument("--seconds", type=float, default=5.0, help="load: seconds per point")
    bench.add_argument("--step", type=int, default=4, help="load: sessions added per point")
    bench.add_argument("--max-sessions", type=int, default=40, help="load: the most tried")
    bench.add_argument("--users", type=int, default=5, help="learning: users per strategy")
    bench.add_argument("--demos", type=int, default=10, help="learning: demos per user")
    bench.add_argument(
        "--held-out", type=int, default=4, help="learning: held-out episodes per user"
    )
    bench.add_argument(
        "--scenes", default="wall", choices=["wall", "hard", "easy"], help="learning: scenes"
    )
    bench.add_argument("--seed", type=int, default=0, help="learning: seed of the users")
    bench.add_argument("--workers", type=int, default=2, help="learning: processes (one user each)")
    bench.add_argument(
        "--plot",
        help="learning: PNG of the learning curves (default learning.png); trajopt: of the "
        "hand's paths (default trajopt.png); '' for none",
    )
    bench.add_argument(
        "--trajopt-scenes", type=int, default=50, help="trajopt: tasks (one per scene)"
    )
    bench.add_argument("--repeats", type=int, default=20, help="trajopt: runs of the repeated task")
    bench.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    bench.set_defaults(run=_bench)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(
        level=logging.INFO if args.verbose else logging.WARNING,
        format="%(asctime)s %(levelname)s %(name)s %(message)s",
        stream=sys.stderr,
    )
    try:
        return args.run(args)
    except ValueError as exc:  # bad flag values (a --cfg, a config path): say so, no trace
        print(f"assist {args.command}: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("assist: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
