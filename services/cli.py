"""The `assist` command line.

assist demo                 # the simulated study, ~3 min on 2 cores, table + plots
assist demo --quick --json  # a small run, one JSON object on stdout
assist bench tick --json    # one assistance tick: p50/p99 and length ratio
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import sys
import time
from pathlib import Path

log = logging.getLogger("assist")


def _demo(args: argparse.Namespace) -> int:
    from sim.study import StudyConfig, run_study, summarize

    scenes = args.scenes if args.scenes is not None else (1 if args.quick else 12)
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
    progress = _progress_bar(config.episodes, args.no_progress)
    try:
        result = run_study(config, on_progress=progress.update)
    finally:
        progress.close()
    summary = summarize(result)
    summary["elapsed_s"] = time.perf_counter() - started
    summary["plots"] = _plots(summary, result, out)
    (out / "demo.json").write_text(json.dumps(summary, indent=2))
    if args.json:
        print(json.dumps(summary))
    else:
        from services.report import format_table

        print(format_table(summary))
        print(f"\nplots: {', '.join(summary['plots'].values())}")
        print(f"figures: {out / 'demo.json'}  ({summary['elapsed_s']:.0f} s)")
    return 0


def _plots(summary: dict, result, out: Path) -> dict:
    from services.report import plot_completion_times, plot_prediction_trace

    plots = {"fig2_completion_time": str(plot_completion_times(summary, out / "fig2_time.png"))}
    if result.trace is not None:
        path = plot_prediction_trace(result.trace, out / "fig3_prediction.png")
        plots["fig3_prediction"] = str(path)
    return plots


class _NoProgress:
    def update(self, n: int) -> None:
        pass

    def close(self) -> None:
        pass


def _progress_bar(total: int, disabled: bool):
    if disabled:
        return _NoProgress()
    from tqdm import tqdm

    return tqdm(total=total, unit="episode", desc="simulated study", file=sys.stderr)


def _bench(args: argparse.Namespace) -> int:
    if args.name == "tick":
        from bench.tick import run

        figures = run()
    else:  # argparse's choices make this unreachable; kept as a clear error anyway
        print(f"assist bench: unknown benchmark {args.name!r}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(figures))
    else:
        for key, value in figures.items():
            print(f"{key:<22} {value:.3f}" if isinstance(value, float) else f"{key:<22} {value}")
    return 0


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
        "predictions. Prints a table (or --json), writes PNG plots and demo.json.",
    )
    demo.add_argument("--quick", action="store_true", help="one scene per difficulty (~20 s)")
    demo.add_argument("--seed", type=int, default=0, help="study seed (default 0)")
    demo.add_argument("--scenes", type=int, help="scenes per difficulty (default 12)")
    demo.add_argument("--workers", type=int, default=2, help="worker processes (default 2)")
    demo.add_argument(
        "--modes", help="comma-separated arbitration modes (default none,timid,aggressive)"
    )
    demo.add_argument("--out", default="out/demo", help="folder for plots (default out/demo)")
    demo.add_argument(
        "--gui",
        action="store_true",
        help="watch one scene per difficulty in a PyBullet window, in real time (needs a display)",
    )
    demo.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    demo.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    demo.set_defaults(run=_demo)

    bench = commands.add_parser(
        "bench",
        help="run a benchmark and print its figures",
        description="Benchmarks print figures measured here and now; compare ratios, "
        "not absolute times, across machines.",
    )
    bench.add_argument("name", choices=["tick"], help="tick: one predict+arbitrate+blend tick")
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
    except KeyboardInterrupt:
        print("assist: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
