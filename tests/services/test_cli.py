import json
import subprocess
import sys

import pytest

from services.cli import build_parser

ASSIST = [sys.executable, "-m", "services.cli"]


def run(*args, timeout=300):
    return subprocess.run([*ASSIST, *args], capture_output=True, text=True, timeout=timeout)


@pytest.mark.parametrize("command", [[], ["demo"], ["bench"]])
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
        "--no-progress",
        "--out",
        str(tmp_path),
    )
    assert result.returncode == 0, result.stderr
    assert "difficulty" in result.stdout and "target" in result.stdout


def test_bench_tick_prints_its_figures():
    result = run("bench", "tick", "--json")
    assert result.returncode == 0, result.stderr
    figures = json.loads(result.stdout)
    assert {"p50_us", "p99_us", "length_ratio"} <= figures.keys()
    assert figures["p50_us"] > 0 and figures["length_ratio"] > 0
