"""assist bench: a benchmark, its figures measured here and now.

assist bench tick --json
assist bench learning --users 3 --plot out/learning.png
assist bench learning --help      # a benchmark's own flags
"""

from __future__ import annotations

import argparse
import importlib
import json
import sys

from cli.parser import Parser

NAME = "bench"
HELP = "run a benchmark and print its figures"
# name -> what it measures; bench/<name>.py declares its own flags and runs it
BENCHES = {
    "tick": "one predict+arbitrate+blend tick: p50/p99, and how it scales with the trajectory",
    "latency": "input to command accepted in the robot, peer and router, and with each P",
    "load": "sessions held at 100 Hz within 5 ms p99",
    "learning": "held-out prediction of simulated users after 0-10 demos, against the default "
    "and the true weights",
    "trajopt": "CHOMP against RRT-Connect on wall scenes: success, times, repeatability",
    "legibility": "learning how simulated observers read the robot's motion (active against "
    "random queries) and the legible motion made for them",
    "training": "simulated users learning to move clearly, with the robot's feedback, with "
    "a wrong one and without it",
    "arbitration": "fixed timid and aggressive (and their yielding twins) against adaptive "
    "arbitration in learning sessions of easy and hard tasks, some starting wrong",
    "eval": "offline evaluation of a store of simulated users' demos and model versions, "
    "timed, and its LeRobot export",
    "ui": "key press in the browser page to command accepted in the robot, several pages at "
    "once, against the bare Python client",
    "faults": "joint limits, deadman, demos, order, leases and stopping under kills and "
    "extreme input",
    "isolation": "under the secure profile, one user trying every key of another's session",
    "fuzz": "hostile messages on every input key while another user's clean session goes on",
    "guessing": "simulated people guessing at once on one legibility service, and while a "
    "new scene's pool is built",
}
DESCRIPTION = (
    "Benchmarks print figures measured here and now; compare ratios, not absolute times, "
    "across machines. "
    + "; ".join(f"{name}: {what}" for name, what in BENCHES.items())
    + ". `assist bench NAME --help` lists a benchmark's own flags."
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("name", choices=BENCHES, help="which benchmark")
    parser.add_argument(
        "options", nargs=argparse.REMAINDER, help="the benchmark's own flags (NAME --help)"
    )


def _parser(name: str, module) -> argparse.ArgumentParser:
    parser = Parser(prog=f"assist bench {name}", description=module.__doc__.split("\n\n")[0])
    module.add_arguments(parser)
    parser.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    return parser


def run(args: argparse.Namespace) -> int:
    module = importlib.import_module(f"bench.{args.name}")
    options = _parser(args.name, module).parse_args(args.options)
    options.verbose = args.verbose
    figures = module.main(options)
    if options.json:
        print(json.dumps(figures))
        return 0
    for line in module.report(figures) if hasattr(module, "report") else _lines(figures):
        print(line)
    sys.stdout.flush()
    return 0


def _lines(figures: dict) -> list[str]:
    return [
        f"{key:<28} {value:.3f}" if isinstance(value, float) else f"{key:<28} {value}"
        for key, value in figures.items()
        if not isinstance(value, list | dict)
    ]
