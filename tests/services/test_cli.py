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
        ["models"],
        ["models", "list"],
        ["models", "show"],
        ["models", "export"],
        ["serve", "robot"],
        ["serve", "goal-learner"],
        ["bench", "tick"],
        ["bench", "learning"],
        ["bench", "trajopt"],
    ],
)
def test_every_command_has_help(command):
    result = run(*command, "--help")
    assert result.returncode == 0
    assert "usage: assist" in result.stdout and len(result.stdout.splitlines()) > 3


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
    from services.supervisor import free_port_base

    nowhere = f"tcp/127.0.0.1:{free_port_base(1)}"
    result = run("status", "-e", nowhere, "--timeout", "0.3")
    assert result.returncode == 1 and "no service is alive" in result.stdout
    result = run("simulate", "-e", nowhere, "--timeout", "0.5")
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
    assert summary["episodes"] == 2 * 4 * 2 * 1
    assert "p_comparison" not in summary  # --quick leaves it out
    assert summary["config"]["modes"] == ["none"]


@pytest.mark.slow
def test_demo_end_to_end_through_the_services(tmp_path):
    """The main job, small: the study and the P comparison with every simulated user a
    client of services started for the run; the table, demo.json and the plots."""
    result = run(
        "demo",
        "--scenes",
        "1",
        "--modes",
        "none",
        "--p-scenes",
        "1",
        "--no-progress",
        "--out",
        str(tmp_path),
    )
    assert result.returncode == 0, result.stderr
    assert "difficulty" in result.stdout and "target" in result.stdout
    assert "P on tasks with an obstacle" in result.stdout
    summary = json.loads((tmp_path / "demo.json").read_text())
    for difficulty in ("easy", "hard"):
        for strategy in ("direct", "axis", "over", "around"):
            cell = summary["prediction"][difficulty][strategy]
            assert 0.0 <= cell["frac_correct"] <= 1.0 and 0.0 <= cell["settled_at"] <= 1.0
        for condition in ("right", "wrong"):
            cell = summary["arbitration"][difficulty][condition]["none"]
            assert cell["time_s"] > 0 and 0.0 <= cell["success_rate"] <= 1.0
    assert summary["episodes"] == 2 * 4 * 2
    assert "easy_direct_frac_correct>=0.8" in summary["targets"]
    comparison = summary["p_comparison"]
    for difficulty in ("hard", "wall"):  # one scene, every strategy
        for mode in ("straight", "optimised"):
            assert comparison[difficulty][mode]["episodes"] == 4
    for path in summary["plots"].values():
        with open(path, "rb") as png:
            assert png.read(8) == b"\x89PNG\r\n\x1a\n"
    assert set(summary["plots"]) == {"fig2_completion_time", "fig3_prediction", "p_comparison"}


def test_bench_tick_prints_its_figures():
    result = run("bench", "tick", "--json")
    assert result.returncode == 0, result.stderr
    figures = json.loads(result.stdout)
    assert {"p50_us", "p99_us", "length_ratio"} <= figures.keys()
    assert figures["p50_us"] > 0 and figures["length_ratio"] > 0
