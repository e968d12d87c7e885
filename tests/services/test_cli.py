import json
import subprocess
import sys

import pytest

from services.cli import build_parser

ASSIST = [sys.executable, "-m", "services.cli"]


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
    assert result.returncode == 2 and "unknown mode 'bold'" in result.stderr
    assert run("bench", "nope").returncode == 2


def test_clients_without_services_say_so():
    from services.up import free_port_base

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


@pytest.mark.slow
def test_demo_quick_end_to_end(tmp_path):
    result = run("demo", "--quick", "--json", "--no-progress", "--out", str(tmp_path))
    assert result.returncode == 0, result.stderr
    summary = json.loads(result.stdout)
    for difficulty in ("easy", "hard"):
        for strategy in ("direct", "axis", "over", "around"):
            cell = summary["prediction"][difficulty][strategy]
            assert 0.0 <= cell["frac_correct"] <= 1.0 and 0.0 <= cell["settled_at"] <= 1.0
        for condition in ("right", "wrong"):
            for mode in ("none", "timid", "aggressive"):
                cell = summary["arbitration"][difficulty][condition][mode]
                assert cell["time_s"] > 0 and 0.0 <= cell["success_rate"] <= 1.0
    assert summary["episodes"] == 2 * 4 * 2 * 3
    assert "p_comparison" not in summary  # --quick leaves it out
    for path in summary["plots"].values():
        with open(path, "rb") as png:
            assert png.read(8) == b"\x89PNG\r\n\x1a\n"
    assert (tmp_path / "demo.json").exists()


def test_demo_table_output(tmp_path):
    result = run(
        "demo",
        "--scenes",
        "1",
        "--modes",
        "none",
        "--workers",
        "1",
        "--p-scenes",
        "1",
        "--no-progress",
        "--out",
        str(tmp_path),
    )
    assert result.returncode == 0, result.stderr
    assert "difficulty" in result.stdout and "target" in result.stdout
    assert "P on tasks with an obstacle" in result.stdout
    comparison = json.loads((tmp_path / "demo.json").read_text())["p_comparison"]
    assert (tmp_path / "p_comparison.png").read_bytes()[:4] == b"\x89PNG"
    for difficulty in ("hard", "wall"):  # through the services: one scene, every strategy
        for mode in ("straight", "optimised"):
            assert comparison[difficulty][mode]["episodes"] == 4


def test_bench_tick_prints_its_figures():
    result = run("bench", "tick", "--json")
    assert result.returncode == 0, result.stderr
    figures = json.loads(result.stdout)
    assert {"p50_us", "p99_us", "length_ratio"} <= figures.keys()
    assert figures["p50_us"] > 0 and figures["length_ratio"] > 0
