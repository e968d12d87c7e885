import json
import subprocess
import sys

import numpy as np
import pytest

from bench.trajopt import deviation, path_cost, plot, run
from learners.assist.optimised import grasp_set
from sim.planning import planner
from sim.rrt import clear, rrt_connect
from sim.world import open_world


def test_path_cost_and_deviation():
    line = np.linspace(np.zeros(7), np.ones(7), 11)
    steps = np.diff(line, axis=0)
    assert path_cost(line) == pytest.approx(
        0.5 * 10 * np.sum(steps**2) + np.sum(np.linalg.norm(steps, axis=1))
    )
    assert deviation(line, line) == 0.0
    assert deviation(line, line + 0.1) == pytest.approx(0.1 * np.sqrt(7))


def test_rrt_connect_finds_a_clear_path_where_one_exists():
    world = open_world(1, "wall")
    try:
        chomp = planner(world, 1)
        goals = grasp_set(world.scene, 1)
        # seeded: the same path in any process; a generous limit, so a slow machine cannot
        # fail the test
        path = rrt_connect(chomp, world.start_joints, goals, 50, seed=7, time_limit=20.0)
        assert path is not None and path.shape == (51, 7)
        np.testing.assert_allclose(path[0], world.start_joints)
        assert all(clear(chomp, q) for q in path)
        world.resume(path[-1], 0.0)
        assert world.at_grasp(1)
    finally:
        world.close()


def test_a_small_run_reports_every_figure(tmp_path):
    figures, paths = run(scenes=2, repeats=3)
    for key in (
        "success_rate",
        "plan_ms_p50",
        "replan_ms_p50",
        "repeat_max_dev_rad",
        "rrt_mean_pairwise_dev_rad",
        "cost_ratio_vs_rrt",
    ):
        assert key in figures
    assert figures["repeat_max_dev_rad"] == 0.0
    assert 0.2 < figures["timed_s_p50"] < 10.0  # each plan timed within the limits, checked
    assert len(paths["chomp"]) == 3
    target = tmp_path / "paths.png"
    plot(paths, str(target))
    assert target.read_bytes()[:4] == b"\x89PNG"


@pytest.mark.slow
def test_the_command_prints_one_json_object(tmp_path):
    command = [sys.executable, "-m", "cli", "bench", "trajopt", "--json"]
    command += ["--scenes", "2", "--repeats", "2", "--plot", str(tmp_path / "t.png")]
    result = subprocess.run(command, capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr
    figures = json.loads(result.stdout)
    assert figures["scenes"] == 2 and (tmp_path / "t.png").exists()
