"""assist study: run a user study from a protocol file (study/protocol.py, docs/study.md).

assist study check examples/fig2.toml                  # is the protocol runnable? what it holds
assist study plan examples/fig2.toml --participant 3   # participant 3's blocks and trials
assist study analyze examples/fig2.toml --simulated 12 # rehearse it with simulated participants
assist study analyze examples/fig2.toml --records study.db   # the figures from stored records
"""

from __future__ import annotations

import argparse
import contextlib
import json
import sys
import time
from dataclasses import asdict
from datetime import datetime
from pathlib import Path

from cli.args import integer
from cli.ui import add_page_arguments, study_records_path

NAME = "study"
HELP = "run a user study from a protocol file"
DESCRIPTION = (
    "A study's protocol (TOML: factors, phases, trials, order, questionnaires; docs/study.md) "
    "checked, and each participant's counterbalanced schedule."
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    actions = parser.add_subparsers(dest="action", required=True, metavar="ACTION")
    check = actions.add_parser(
        "check",
        help="check a protocol file and say what it holds",
        description="Reads PROTOCOL, says what is wrong with it (where and why), or what it "
        "holds: factors, phases, trials per participant, how many participants a full "
        "counterbalancing cycle takes.",
    )
    plan = actions.add_parser(
        "plan",
        help="a participant's blocks and trials",
        description="The schedule participant number N (0, 1, ... in the order they enrol) "
        "gets: their between-subject levels, blocks in order, each trial's conditions and "
        "scene seed, and what is asked after each block.",
    )
    plan.add_argument(
        "--participant", type=integer(0), default=0, metavar="N", help="participant number (0)"
    )
    analyze = actions.add_parser(
        "analyze",
        help="the study's figures and tests from its records (or from simulated participants)",
        description="Fig. 2's cells (time, success, preference by difficulty x correctness x "
        "mode, with n and intervals), fig. 3's P(target) along the trials, a mixed-effects "
        "model (participant as random effect) and paired tests, from the records of a study "
        "run (--records), or from N simulated participants run now through services started "
        "for the run (--simulated N), so a lab can rehearse the whole study. Writes "
        "analysis.json, fig2.png (and with --simulated the records, study.db) into a folder "
        "of its own under --out.",
    )
    run = actions.add_parser(
        "run",
        help="a participant's study in their browser, on the running services",
        description="Serves the participant's page (as `assist ui` does) with the study for "
        "them: the consent screen, each trial of their counterbalanced schedule (the target "
        "told where the protocol says so, and sent to the services with the trial), the "
        "questionnaires after each block; and prints the page's address. A new participant "
        "is enrolled (a pseudonymous id is made) unless --participant names one, who goes "
        "on where they were. The records go to --records (default: studies/NAME.db). Ctrl-C "
        "stops it; a trial running then is run again next time.",
    )
    run.add_argument("--participant", metavar="ID", help="a participant enrolled before")
    run.add_argument("--records", help="the study's records file (default studies/NAME.db)")
    add_page_arguments(run)
    source = analyze.add_mutually_exclusive_group(required=True)
    source.add_argument(
        "--simulated", type=integer(1), metavar="N", help="run N simulated participants now"
    )
    source.add_argument("--records", help="a study run's records (its study.db)")
    analyze.add_argument("--out", default="out/study", help="where the run folder goes")
    analyze.add_argument(
        "--concurrency", type=integer(1), default=6, help="participants at once (6)"
    )
    analyze.add_argument("--no-progress", action="store_true", help="no progress on stderr")
    status = actions.add_parser(
        "status",
        help="each participant of a study run and where they are",
        description="One line per participant: their id, number, kind, between-subject "
        "levels, consent, trials done of their schedule, answers given, and their step.",
    )
    export = actions.add_parser(
        "export",
        help="a study run's records as CSV (and its demos as a LeRobot dataset)",
        description="participants.csv, trials.csv and answers.csv under --out, stripped of "
        "anything identifying (pseudonymous ids, no times of day, no free text unless "
        "--free-text); with --db (the services' store, where the demos are), the study's "
        "demos as a LeRobot v3 dataset under OUT/lerobot.",
    )
    export.add_argument("--out", type=Path, required=True, help="the folder to write into")
    export.add_argument("--db", help="the store holding the study's demos (for LeRobot)")
    export.add_argument("--free-text", action="store_true", help="include free-text answers")
    for sub in (status, export):
        sub.add_argument("--records", help="the study's records (default studies/NAME.db)")
    for sub in (check, plan, analyze, run, status, export):
        sub.add_argument("protocol", metavar="PROTOCOL", help="the protocol file (TOML)")
    for sub in (check, plan, analyze, status):
        sub.add_argument("--json", action="store_true", help="print one JSON object")


def run(args: argparse.Namespace) -> int:
    from study.design import between_groups, schedule
    from study.protocol import ProtocolFileError, load

    try:
        protocol = load(args.protocol)
    except ProtocolFileError as exc:
        print(f"assist study: {exc}", file=sys.stderr)
        return 2
    if args.action == "run":
        return _run_study(args, protocol)
    if args.action in ("status", "export"):
        path = Path(args.records or Path("studies") / f"{protocol.name}.db")
        if not path.is_file():
            print(f"assist study: no records at {path}", file=sys.stderr)
            return 2
        return (
            _status(args, protocol, path)
            if args.action == "status"
            else _export(args, protocol, path)
        )
    if args.action == "analyze":
        try:
            return _analyze(args, protocol)
        except KeyboardInterrupt:
            print("assist study: interrupted", file=sys.stderr)
            return 130
    if args.action == "check":
        summary = _summary(protocol, between_groups(protocol), schedule(protocol, 0))
        print(json.dumps(summary) if args.json else _check_text(summary))
        return 0
    blocks = schedule(protocol, args.participant)
    if args.json:
        print(json.dumps({"participant": args.participant, "blocks": [asdict(b) for b in blocks]}))
        return 0
    for line in _plan_text(blocks, tuple(protocol.factors)):
        print(line)
    return 0


def _summary(protocol, groups: list[dict], blocks: list) -> dict:
    trials = [t for b in blocks for t in b.trials]
    return {
        "name": protocol.name,
        "title": protocol.title,
        "factors": {
            f.name: {"levels": list(f.levels), "assignment": f.assignment}
            for f in protocol.factors.values()
        },
        "phases": [p.name for p in protocol.phases],
        "blocks": len(blocks),
        "trials": len(trials),
        "practice_trials": sum(t.practice for t in trials),
        "between_groups": len(groups),
    }


def _check_text(summary: dict) -> str:
    factors = ", ".join(
        f"{name} ({f['assignment']}: {' / '.join(f['levels'])})"
        for name, f in summary["factors"].items()
    )
    return (
        f"{summary['name']}: {summary['title']}\n"
        f"factors: {factors}\n"
        f"phases: {', '.join(summary['phases'])}; per participant {summary['blocks']} blocks, "
        f"{summary['trials']} trials ({summary['practice_trials']} practice)\n"
        f"between-subject groups: {summary['between_groups']}\n"
        "the protocol can be run"
    )


def _plan_text(blocks: list, factors: tuple[str, ...]) -> list[str]:
    """The schedule as a person reads it: each trial's levels of the study's factors."""
    lines = []
    for block in blocks:
        levels = ", ".join(f"{k}={v}" for k, v in block.levels.items()) or "one block"
        lines.append(f"{block.phase} block {block.index}: {levels}")
        for trial in block.trials:
            levels = ", ".join(f"{k}={trial.conditions[k]}" for k in factors)
            kind = "practice" if trial.practice else "trial"
            told = "target told" if trial.target_told else "target withheld"
            lines.append(f"  {kind:<8} seed {trial.seed:<7} {trial.task:<6} {told}  {levels}")
        if block.questionnaire:
            lines.append(f"  then: {', '.join(block.questionnaire)}")
        if block.break_s:
            lines.append(f"  break {block.break_s:.0f} s")
    return lines


def _analyze(args: argparse.Namespace, protocol) -> int:
    from study.records import StudyRecords
    from study.report import analysis, format_table, plot_fig2, plot_fig3, plot_legibility

    started = time.monotonic()
    out = Path(args.out) / f"{protocol.name}-{datetime.now().strftime('%Y%m%d-%H%M%S')}"
    out.mkdir(parents=True, exist_ok=True)
    if args.simulated:
        path = out / "study.db"
        with StudyRecords(path) as records:
            _rehearse(args, protocol, records, out)
    else:
        path = Path(args.records)
        if not path.is_file():
            print(f"assist study: no records at {path}", file=sys.stderr)
            return 2
    with StudyRecords(path) as records:
        summary = analysis(records, protocol)
    if not summary["trials"]:
        print(f"assist study: {path} holds no trials of {protocol.name}", file=sys.stderr)
        return 1
    summary["simulated"] = args.simulated
    summary["records"] = str(path)
    plots = {"fig2": plot_fig2, "fig3": plot_fig3} if "cells" in summary else {}
    if "legibility" in summary:
        plots["legibility"] = plot_legibility
    summary["plots"] = {
        name: str(plot(summary, out / f"{name}.png")) for name, plot in plots.items()
    }
    summary["elapsed_s"] = time.monotonic() - started
    (out / "analysis.json").write_text(json.dumps(summary, indent=2))
    if args.json:
        print(json.dumps(summary))
    else:
        print(format_table(summary))
        print(f"\nwrote {out / 'analysis.json'} and {', '.join(summary['plots'].values())}")
    return 0


def _rehearse(args: argparse.Namespace, protocol, records, out: Path) -> None:
    """Simulated participants through services started for the run (robot and assist on
    free loopback ports: the study runs under the default weights, as people would)."""
    import zenoh

    from cli.progress import progress_bar
    from services.bus import zenoh_config
    from services.registry import SESSION_SERVICES
    from services.supervisor import Supervisor
    from study.design import schedule
    from study.simulated import learns, run_simulated, watches

    trials = sum(len(b.trials) for k in range(args.simulated) for b in schedule(protocol, k))
    services, extra = SESSION_SERVICES, {}
    if learns(protocol):  # the goal-learner's reports: the feedback, and t_c on every trial
        services = (*services, "goal-learner")
        extra["goal-learner"] = ["--db", str(out / "assist.db")]
    if watches(protocol):  # the guesses and probes: the legibility service, on the same store
        services = (*services, "legibility")
        extra["legibility"] = ["--db", str(out / "assist.db")]
    supervisor = Supervisor.on_free_ports(services, extra=extra, log_path=out / "services.log")
    with contextlib.ExitStack() as stack:
        stack.enter_context(supervisor)
        bar = stack.enter_context(
            progress_bar(trials, args.no_progress, "trial", f"{protocol.name}, simulated")
        )
        supervisor.wait_ready()
        zsession = stack.enter_context(
            zenoh.open(zenoh_config(connect=supervisor.client_endpoints()))
        )
        run_simulated(
            zsession, protocol, records, args.simulated, args.concurrency, lambda: bar.update(1)
        )


def _run_study(args: argparse.Namespace, protocol) -> int:
    from cli.ui import serve_pages
    from study.records import StudyRecords
    from ui.study_page import StudyHost

    path = study_records_path(protocol, args.records)
    with StudyRecords(path) as records:
        if args.participant:
            found = records.participant(args.participant)
            if found is None or found["protocol"] != protocol.name:
                print(
                    f"assist study: no participant {args.participant!r} of {protocol.name} "
                    f"in {path}",
                    file=sys.stderr,
                )
                return 2
            pid = args.participant
        else:
            pid = None

        def study_of(zsession):
            nonlocal pid
            host = StudyHost(zsession, protocol, records)
            if pid is None:
                pid, number = host.enrol()
                print(f"enrolled participant {pid} (number {number}) of {protocol.name}")
            return host

        def ready(url: str) -> None:
            print(
                f"{protocol.name}: participant {pid}: {url}?user={pid}   "
                f"experimenter: {url}experimenter   records: {path}",
                flush=True,
            )

        return serve_pages(args, "assist study", ready, study_of=study_of)


def _status(args: argparse.Namespace, protocol, path: Path) -> int:
    from study.records import StudyRecords, participant_rows

    with StudyRecords(path) as records:
        rows = participant_rows(records, protocol)
    if args.json:
        print(json.dumps({"protocol": protocol.name, "records": str(path), "participants": rows}))
        return 0
    if not rows:
        print(f"{protocol.name}: no participants yet in {path}")
        return 0
    print(f"{'participant':<12} {'number':>6} {'kind':<16} {'trials':>9} {'answers':>7}  step")
    for r in rows:
        group = " ".join(f"{k}={v}" for k, v in r["group"].items())
        print(
            f"{r['participant']:<12} {r['number']:>6} {r['kind']:<16} "
            f"{r['trials']:>4}/{r['of']:<4} {r['answers']:>7}  {r['step']} {group}".rstrip()
        )
    return 0


def _export(args: argparse.Namespace, protocol, path: Path) -> int:
    from study.export import export_csv, study_demo_ids
    from study.records import StudyRecords

    if args.out.exists() and any(args.out.iterdir()):
        print(f"assist study: {args.out} is not empty", file=sys.stderr)
        return 2
    with StudyRecords(path) as records:
        counts = export_csv(records, protocol, args.out, args.free_text)
        demo_ids = study_demo_ids(records, protocol)
    print(
        f"wrote {args.out}: {counts['participants']} participants, {counts['trials']} trials, "
        f"{counts['answers']} answers"
    )
    if args.db:
        from services.export import export_lerobot
        from services.store import Store, StoreError, existing_path

        try:
            store_path = existing_path(args.db)
        except StoreError as exc:
            print(f"assist study: {exc}", file=sys.stderr)
            return 1
        with Store(store_path) as store:
            done = export_lerobot(store, args.out / "lerobot", demo_ids=demo_ids)
        print(
            f"wrote {args.out / 'lerobot'}: {done.episodes} of the study's {len(demo_ids)} "
            "demos (a LeRobot v3 dataset)"
        )
    return 0
