"""The comparison of the two P: its users and its summary."""

from __future__ import annotations

import pytest

from sim.study import StudyConfig, p_row, p_scene_seed, p_user, scene_seed, summarize_predictions


def test_the_p_comparison_uses_the_study_s_hard_scenes_and_fixed_users():
    assert p_scene_seed(0, "hard", 2) == scene_seed(StudyConfig(), "hard", 2)
    a, b = p_user(0, "wall", 1, 2, 4), p_user(0, "wall", 1, 2, 4)
    assert a == b and 0 <= a[1] < 4
    assert p_user(0, "hard", 1, 2, 4) != a  # each kind of scene has its own users


def test_the_summary_pairs_each_user_s_two_episodes():
    rows = [
        p_row("wall", 0, 0, "straight", True, 6.0),
        p_row("wall", 0, 0, "optimised", True, 4.5),
        p_row("wall", 0, 1, "straight", True, 5.0),
        p_row("wall", 0, 1, "optimised", False, 40.0),  # a time-out: not in the times
    ]
    out = summarize_predictions(rows, scenes=1)
    assert "hard" not in out and out["scenes"] == 1
    cell = out["wall"]
    assert cell["straight"] == {"episodes": 2, "success_rate": 1.0, "time_s_mean": 5.5}
    assert cell["optimised"] == {"episodes": 2, "success_rate": 0.5, "time_s_mean": 4.5}
    assert cell["time_ratio_optimised/straight"] == pytest.approx(0.75)
    assert cell["time_ratio_median"] == pytest.approx(0.75)
    assert [p["strategy"] for p in cell["pairs"]] == ["direct", "axis"]
    assert cell["pairs"][1]["optimised_s"] == 40.0 and not cell["pairs"][1]["optimised_success"]


def test_the_p_comparison_plot(tmp_path):
    from services.report import plot_p_comparison

    rows = [
        p_row("wall", 0, s, m, s == 0, 5.0 + s) for s in range(2) for m in ("straight", "optimised")
    ]
    path = plot_p_comparison(summarize_predictions(rows, scenes=1), tmp_path / "p.png")
    assert path.read_bytes()[:4] == b"\x89PNG"
