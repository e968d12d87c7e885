import json
import subprocess
import sys

import pytest

from cli import build_parser

ASSIST = [sys.executable, "-m", "cli"]


def run(*args, timeout=300):
    return subprocess.run([*ASSIST, *args], capture_output=True, text=True, timeout=timeout)


@pytest.mark.parametrize(
    "command",
    [
        [],
        ["demo"],
        ["bench"],
        ["serve"],
        ["up"],
        ["router"],
        ["status"],
        ["simulate"],
        ["drive"],
        ["guess"],
        ["models"],
        ["models", "list"],
        ["models", "show"],
        ["models", "export"],
        ["feedback"],
        ["export"],
        ["serve", "robot"],
        ["serve", "goal-learner"],
        ["serve", "legibility"],
        ["bench", "tick"],
        ["bench", "legibility"],
        ["bench", "learning"],
        ["bench", "trajopt"],
        ["bench", "training"],
        ["bench", "arbitration"],
    ],
)
def test_every_command_has_help(command):
    result = run(*command, "--help")
    assert result.returncode == 0
    assert "usage: assist" in result.stdout and len(result.stdout.splitlines()) > 3


@pytest.mark.parametrize(
    ("command", "usage", "said"),
    [
        (["demo", "--quik"], "usage: assist demo ", "--quik (did you mean --quick?)"),
        (["models", "list", "--jsn"], "usage: assist models list ", "did you mean --json?"),
        (["bench", "tick", "--tiks", "3"], "usage: assist bench tick ", "did you mean --ticks?"),
        (["dmeo"], "usage: assist ", "did you mean 'demo'?"),
        (["eval", "--kind", "obsrver"], "usage: assist eval ", "did you mean 'observer'?"),
        (
            ["feedback", "--user", "a", "b"],
            "usage: assist feedback ",
            "unrecognized arguments: b",
        ),
    ],
)
def test_a_wrong_flag_gets_its_commands_usage_and_the_closest_flag(command, usage, said):
    result = run(*command)
    assert result.returncode == 2
    assert result.stderr.startswith(usage) and said in result.stderr, result.stderr


def test_every_subcommand_is_described():
    parser = build_parser()
    sub = next(a for a in parser._actions if a.dest == "command")
    for name, child in sub.choices.items():
        assert child.description, name


def test_bad_arguments_give_clear_errors(tmp_path):
    result = run("demo", "--quick", "--modes", "none,bold", "--out", str(tmp_path))
    assert result.returncode == 2 and "unknown arbitration 'bold'" in result.stderr
    assert result.stderr.count("aggressive") == 1  # the modes, listed once
    assert run("bench", "nope").returncode == 2
    result = run("simulate", "--users", "0")
    assert result.returncode == 2 and "--users: must be 1 to 64, got 0" in result.stderr
    result = run("demo", "--scenes", "0")
    assert result.returncode == 2 and "--scenes: must be at least 1, got 0" in result.stderr
    result = run("drive", "--user", "a", "--seed", "-3")
    assert result.returncode == 2 and "--seed: must be at least 0, got -3" in result.stderr
    result = run("bench", "tick", "--ticks", "nine")
    assert result.returncode == 2 and "--ticks: must be a whole number" in result.stderr


def test_clients_without_services_say_so():
    from services.ports import loopback_endpoint

    with loopback_endpoint() as nowhere:
        result = run("status", "-e", nowhere, "--timeout", "0.3")
        assert result.returncode == 1 and "no service is alive" in result.stdout
        result = run("simulate", "--use-running", "-e", nowhere, "--timeout", "0.5")
        assert result.returncode == 2 and "services not alive" in result.stderr
    result = run("status", "--cfg", "nonsense")
    assert result.returncode == 2 and "KEY:VALUE" in result.stderr
    result = run("status", "-c", "/nonexistent.json5")
    assert result.returncode == 2 and "does not exist" in result.stderr


def test_drive_needs_a_terminal():
    result = subprocess.run(
        [*ASSIST, "drive", "--user", "alice"],
        capture_output=True,
        text=True,
        stdin=subprocess.DEVNULL,
        timeout=60,
    )
    assert result.returncode == 2 and "needs a terminal" in result.stderr


def test_gui_without_a_display_is_a_clear_error(tmp_path, monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    result = run("demo", "--gui", "--out", str(tmp_path))
    assert result.returncode == 2 and "needs a display" in result.stderr


def test_guess_gui_without_a_display_names_the_alternatives(monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    result = run("guess", "--user", "alice", "--gui")
    assert result.returncode == 2 and "needs a display" in result.stderr
    assert "assist view" in result.stderr


def test_demo_quick_in_process_prints_one_json_object(tmp_path):
    result = run(
        "demo",
        "--quick",
        "--in-process",
        "--modes",
        "none",
        "--json",
        "--no-progress",
        "--out",
        str(tmp_path),
    )
    assert result.returncode == 0, result.stderr
    summary = json.loads(result.stdout)
    assert summary["episodes"] == 2 * 4 * 3 * 1  # difficulties x users x conditions x modes
    assert "p_comparison" not in summary  # --quick leaves it out
    assert summary["config"]["modes"] == ["none"]


@pytest.mark.slow
def test_demo_end_to_end_through_the_services(tmp_path):
    """The main job, small, all of it through services started for the run: the table,
    demo.json in the run's folder, and the plots."""
    result = run(
        "demo",
        "--full",
        "--quick",
        "--modes",
        "none",
        "--learners",
        "0",
        "--no-progress",
        "--out",
        str(tmp_path),
    )
    assert result.returncode == 0, result.stderr
    assert "difficulty" in result.stdout and "target" in result.stdout
    summary = json.loads((tmp_path / "latest" / "demo.json").read_text())
    for difficulty in ("easy", "hard"):
        for strategy in ("direct", "axis", "over", "around"):
            cell = summary["prediction"][difficulty][strategy]
            assert 0.0 <= cell["frac_correct"] <= 1.0 and 0.0 <= cell["settled_at"] <= 1.0
        for condition in ("right", "wrong", "robot_wrong"):
            cell = summary["arbitration"][difficulty][condition]["none"]
            assert cell["time_s"] > 0 and 0.0 <= cell["success_rate"] <= 1.0
            assert cell["time_s_ci95"] >= 0 and cell["timeouts"] >= 0 and cell["n"] == 4
            assert cell["input_integral"] > 0 and cell["robot_share"] == 0.0  # unassisted
            assert cell["idle_s"] >= 0 and cell["disagreement_rad"] == 0.0
    assert summary["episodes"] == 2 * 4 * 3
    assert "easy_direct_frac_correct>=0.8" in summary["targets"]
    assert "p_comparison" not in summary and "services_check" not in summary
    for path in summary["plots"].values():
        with open(path, "rb") as png:
            assert png.read(8) == b"\x89PNG\r\n\x1a\n"
    assert set(summary["plots"]) == {"fig2_completion_time", "fig2_effort", "fig3_prediction"}


@pytest.mark.slow
def test_the_default_demo_checks_that_the_services_give_the_same_episodes(tmp_path):
    """In process (the P comparison too), then a segment again through the services, the
    optimised P among it, then simulated users teaching a goal-learner, whose store `assist
    eval` reads next; the run's folder holds what it wrote and nothing else."""
    first = run(
        "demo",
        "--quick",
        "--modes",
        "none",
        "--p-scenes",
        "1",
        "--check",
        "1",
        "--learners",
        "2",
        "--learning-episodes",
        "3",
        "--no-progress",
        "--out",
        str(tmp_path),
        "--name",
        "first",
        # a guard against a hang, not a timing: 75-160 s in CI on this 2-vCPU host, the
        # physics now holding the datasheet's limits every step (docs/services.md)
        timeout=900,
    )
    assert first.returncode == 0, first.stderr
    assert "P on tasks with an obstacle" in first.stdout
    assert "through the services: 8 of 8 episodes (4 sessions) the same" in first.stdout
    summary = json.loads((tmp_path / "first" / "demo.json").read_text())
    assert summary["services_check"] == {"sessions": 4, "episodes": 8, "same": 8, "different": []}
    for difficulty in ("hard", "wall"):  # one scene, every strategy, each P
        for policy in ("straight", "optimised"):
            assert summary["p_comparison"][difficulty][policy]["episodes"] == 4
    learning = summary["learning"]
    assert learning["users"] == 2 and learning["episodes"] == 6 and learning["demos"] >= 1
    store = tmp_path / "first" / "assist.db"
    assert learning["store"] == str(store) and f"assist eval --db {store}" in first.stdout
    scored = run("eval", "--db", str(store), "--out", str(tmp_path / "eval"), "--no-progress")
    assert scored.returncode == 0, scored.stderr
    body = json.loads((tmp_path / "eval" / "latest" / "eval.json").read_text())
    assert len(body["users"]) == 2
    assert sum(u["demos"]["stored"] for u in body["users"].values()) == learning["demos"]
    assert (tmp_path / "latest").resolve() == (tmp_path / "first").resolve()  # completed
    assert sorted(p.name for p in (tmp_path / "first").iterdir()) == [  # no lock files left
        "assist.db",
        "demo.json",
        "fig2_effort.png",
        "fig2_time.png",
        "fig3_prediction.png",
        "learning.log",
        "p_comparison.png",
        "services.log",
    ]


def _pool_workers_ready(pid: int) -> int:
    """How many of a process's spawned pool workers ignore SIGINT already (their
    initializer has run), read from /proc."""
    from pathlib import Path

    ready = 0
    for child in Path(f"/proc/{pid}/task/{pid}/children").read_text().split():
        try:
            command = Path(f"/proc/{child}/cmdline").read_bytes()
            status = Path(f"/proc/{child}/status").read_text()
        except FileNotFoundError:
            continue
        ignored = next(line for line in status.splitlines() if line.startswith("SigIgn:"))
        if b"spawn_main" in command and int(ignored.split()[1], 16) & 0b10:  # SIGINT's bit
            ready += 1
    return ready


def test_an_interrupted_demo_leaves_latest_where_it_was_and_prints_no_traceback(tmp_path):
    """Ctrl-C (SIGINT to the whole process group, as a terminal sends it) while the
    workers run: the run's folder is renamed NAME-interrupted, latest still points at the
    last completed run, and no worker prints its KeyboardInterrupt."""
    import contextlib
    import os
    import signal
    import time

    done = tmp_path / "done"
    done.mkdir()
    (tmp_path / "latest").symlink_to("done", target_is_directory=True)
    proc = subprocess.Popen(
        [*ASSIST, "demo", "--in-process", "--scenes", "2", "--out", str(tmp_path)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
        env={**os.environ, "PYTHONFAULTHANDLER": "1"},  # SIGABRT dumps every thread's stack
        # as from a terminal: a suite started in the background by a script (no job control)
        # inherits SIGINT ignored, and so would the demo, which then rightly runs on
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    deadline = time.monotonic() + 120
    while _pool_workers_ready(proc.pid) < 2:  # both spawned, their SIGINT handling set
        assert time.monotonic() < deadline and proc.poll() is None
        time.sleep(0.1)
    os.killpg(proc.pid, signal.SIGINT)
    try:
        _, err = proc.communicate(timeout=60)
    except subprocess.TimeoutExpired:  # say where it was
        os.kill(proc.pid, signal.SIGABRT)
        _, err = proc.communicate(timeout=30)
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)  # its workers
        pytest.fail(f"the demo did not stop within 60 s of SIGINT; its threads:\n{err[-8000:]}")
    assert proc.returncode == 130, err
    (run_folder,) = [p for p in tmp_path.iterdir() if p.name not in ("done", "latest")]
    assert run_folder.name.endswith("-interrupted")
    assert (tmp_path / "latest").resolve() == done.resolve()
    assert "Traceback" not in err and "SpawnPoolWorker" not in err, err
    assert f"interrupted; what it wrote is in {run_folder}" in err


def test_bench_tick_prints_its_figures():
    result = run("bench", "tick", "--json")
    assert result.returncode == 0, result.stderr
    figures = json.loads(result.stdout)
    assert {"p50_us", "p99_us", "length_ratio"} <= figures.keys()
    assert figures["p50_us"] > 0 and figures["length_ratio"] > 0


def test_simulated_guessers_run_through_services_of_their_own(tmp_path):
    result = run(
        "simulate", "--guessers", "2", "--queries", "3", "--json", "--db", str(tmp_path / "g.db")
    )
    assert result.returncode == 0, result.stderr
    rows = json.loads(result.stdout)["guessers"]
    assert [r["answered"] for r in rows] == [3, 3] and all(r["model_version"] == 3 for r in rows)


def test_feedback_prints_a_users_history_and_plots_it(tmp_path, rng):
    from services.store import Store
    from tests.services.test_store import feedback_of, make_demo

    db = tmp_path / "assist.db"
    with Store(db) as store:
        for episode, settled_at in enumerate((0.8, 0.5, 0.2)):
            demo = make_demo(rng, user="fred", episode=episode)
            store.add_demo(demo, feedback=feedback_of(demo, settled_at))
    png = tmp_path / "fred.png"
    result = run("feedback", "--user", "fred", "--db", str(db), "--plot", str(png))
    assert result.returncode == 0, result.stderr
    rows = [line.split() for line in result.stdout.splitlines()[1:4]]
    assert [row[4] for row in rows] == ["0.80", "0.50", "0.20"]
    assert "latest:" in result.stdout and png.stat().st_size > 10_000
    as_json = run("feedback", "--user", "fred", "--db", str(db), "--json", "--no-plot")
    assert [r["live"]["settled_at"] for r in json.loads(as_json.stdout)] == [0.8, 0.5, 0.2]
    unknown = run("feedback", "--user", "nobody", "--db", str(db), "--no-plot")
    assert unknown.returncode == 1 and "no user 'nobody'" in unknown.stderr
