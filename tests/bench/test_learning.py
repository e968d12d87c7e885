import json
import subprocess
import sys

import numpy as np
import pytest

from bench.learning import (
    LearningConfig,
    UserJob,
    accuracy,
    path_deviation,
    plot,
    record_episode,
    rejection_rates,
    run_user,
    summarize,
)
from learners.base.geometry import hand_orientation
from learners.intent.features import DEFAULT_WEIGHTS
from sim.scenes import make_scene
from sim.users import sample_true_weights, sample_user

TINY = LearningConfig(users=1, demos=3, held_out=1, workers=1)


@pytest.fixture(scope="module")
def results():
    return [
        run_user(UserJob("around", 0, False, TINY)),
        run_user(UserJob("around", 0, True, TINY)),
    ]


def test_a_user_gives_a_learning_curve_and_timings(results):
    clean = results[0]
    assert set(clean["after"]) == {"0", "1", "3"}
    for value in [clean["default"], clean["oracle"], *clean["after"].values()]:
        assert 0.0 <= value <= 1.0
    assert clean["after"]["0"] == clean["default"]  # no demo yet: the default weights
    assert clean["reached"] > 0.5
    assert len(clean["timings"]["model_write_ms"]) == TINY.demos
    assert len(clean["learned_weights"]) == len(DEFAULT_WEIGHTS)


def test_a_corrupted_user_is_learned_with_and_without_rejection(results):
    corrupted = results[1]
    assert len(corrupted["bent"]) == round(TINY.corrupted_fraction * TINY.demos)
    assert 0.0 <= corrupted["with_rejection"] <= 1.0
    assert 0.0 <= corrupted["without_rejection"] <= 1.0


def test_the_corrupted_runs_clean_demos_are_assisted_so_the_rule_could_drop_them(results):
    corrupted = results[1]
    assert "rejection" in summarize(results)
    assert len(corrupted["at_a_goal"]) == TINY.demos


def test_the_rejection_rule_is_judged_on_clean_and_bent_demos_that_reached_a_goal():
    rows = [
        {"kept": [1.0, 0.0, 0.5, 0.0], "bent": [1, 3], "at_a_goal": [True, True, True, False]},
        {"kept": [0.0, 1.0], "bent": [], "at_a_goal": [True, True]},
    ]
    rates = rejection_rates(rows)
    assert rates["clean_demos"] == 4 and rates["bent_demos"] == 1  # demo 3 reached no goal
    assert rates["false_positive_rate"] == 0.25 and rates["clean_halved"] == 0.25
    assert rates["true_positive_rate"] == 1.0 and rates["bent_halved"] == 0.0


def test_the_rejection_rule_is_judged_by_path_against_the_users_own_second_try():
    rows = [
        {
            "kept": [1.0, 0.0, 0.0],
            "bent": [1],
            "at_a_goal": [True, True, True],
            "deviation_m": [0.01, 0.2, 0.02],
            "noise_floor_m": [0.03, 0.03, 0.03],
        }
    ]
    by_path = rejection_rates(rows)["by_path"]
    assert by_path["clean_demos"] == 2 and by_path["bent_demos"] == 1
    assert by_path["false_positive_rate"] == 0.5 and by_path["true_positive_rate"] == 1.0
    assert "by_path" not in rejection_rates(
        [{k: rows[0][k] for k in ("kept", "bent", "at_a_goal")}]
    )


def test_path_deviation_is_the_distance_at_equal_fractions_of_length_whatever_the_speed():
    line = np.linspace([0.0, 0.0, 0.0], [1.0, 0.0, 0.0], 11)
    slow_then_fast = np.array([[x**2, 0.0, 0.0] for x in np.linspace(0, 1, 40)])
    assert path_deviation(slow_then_fast, line) < 1e-3
    assert path_deviation(line + np.array([0.0, 0.05, 0.0]), line) == pytest.approx(0.05)


def test_a_second_try_keeps_the_scene_and_goal_and_draws_the_noise_afresh(results):
    job = UserJob("around", 0, True, TINY)
    rng = np.random.default_rng(0)
    params = sample_user("around", rng)
    weights = sample_true_weights("around", rng)
    scene, first = record_episode(job, 2, 0, params, weights)
    again_scene, again = record_episode(job, 2, 0, params, weights, retry=1)
    assert scene.to_dict() == again_scene.to_dict() and first["goal"] == again["goal"]
    assert not np.allclose(first["user_twist"][:50], again["user_twist"][:50])
    corrupted = results[1]
    assert len(corrupted["deviation_m"]) == len(corrupted["noise_floor_m"]) == TINY.demos


def test_figures_and_plot(results, tmp_path):
    figures = summarize(results)
    row = figures["strategies"]["around"]
    assert {"default", "oracle", "after", "default_straight"} <= row.keys()
    assert {"with_rejection", "without_rejection", "oracle"} <= figures["corrupted"].keys()
    assert figures["update_ms_p50"] > 0 and figures["store_write_ms_p50"] > 0
    path = tmp_path / "curves.png"
    plot(figures, str(path))
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_accuracy_counts_the_ticks_the_argmax_is_right():
    scene = make_scene(2, "wall")
    goal = 0
    target = scene.objects[goal].grasps[0].pregrasp
    start = scene.start_position
    quat = hand_orientation(np.array([0.0, 0.0, -1.0]), np.array([0.0, -1.0, 0.0]))
    ticks = 100
    positions = np.linspace(start, target, ticks)
    twist = np.zeros((ticks, 6))
    twist[:, :3] = (target - start) / (ticks * 0.01)
    demo = {
        "ticks": ticks,
        "dt": 0.01,
        "goal": goal,
        "position": positions,
        "orientation": np.tile(quat, (ticks, 1)),
        "user_twist": twist,
    }
    right = accuracy(demo, scene, DEFAULT_WEIGHTS)
    demo["goal"] = 1
    assert 0.0 <= accuracy(demo, scene, DEFAULT_WEIGHTS) < right


@pytest.mark.slow
def test_the_command_prints_the_figures_the_issue_names(tmp_path):
    png = tmp_path / "learning.png"
    command = [sys.executable, "-m", "cli", "bench", "learning", "--json"]
    command += ["--users", "1", "--demos", "1", "--held-out", "1", "--plot", str(png)]
    command += ["--keep", str(tmp_path / "stores")]
    result = subprocess.run(command, capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stderr
    kept = tmp_path / "stores" / "axis-0-clean.db"
    scored = subprocess.run(
        [sys.executable, "-m", "cli", "eval", "--db", str(kept), "--out", str(tmp_path / "e")],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert scored.returncode == 0, scored.stderr
    body = json.loads((tmp_path / "e" / "latest" / "eval.json").read_text())
    (user,) = body["users"].values()
    assert user["demos"]["stored"] == 1 and user["versions"] == [1]
    figures = json.loads(result.stdout)
    assert set(figures["strategies"]) == {"direct", "axis", "over", "around"}
    for row in figures["strategies"].values():
        assert {"default", "oracle", "after"} <= row.keys()
        assert set(row["after"]) == {"0", "1"}
    assert {"update_ms_p50", "store_write_ms_p50", "corrupted"} <= figures.keys()
    assert png.exists()
