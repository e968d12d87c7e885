"""The study's orchestration: its plans, its records, the P comparison's users and summary,
whichever runner executes the sessions."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from sim.episode import EpisodeResult
from sim.study import (
    EpisodeRecord,
    InProcessRunner,
    SessionOutcome,
    StudyConfig,
    StudyResult,
    p_scene_seed,
    policy_plans,
    run_study,
    scene_seed,
    study_plans,
    summarize,
    summarize_policies,
)


def record(difficulty, scene, strategy, policy, success, time_s) -> EpisodeRecord:
    result = EpisodeResult(success, time_s, 1.0, 0.0, round(time_s * 100))
    user = f"p-{difficulty}-{scene}-{strategy}-{policy}"
    return EpisodeRecord(
        user, difficulty, scene, strategy, "right", "aggressive", policy, 4, result
    )


def test_the_p_comparison_uses_the_study_s_hard_scenes_and_the_same_users_with_each_p():
    assert p_scene_seed(0, "hard", 2) == scene_seed(StudyConfig(), "hard", 2)
    plans = policy_plans(scenes=2, seed=0)
    assert len(plans) == 2 * 2 * 4 * 2  # kinds x scenes x strategies x P
    by_user: dict = {}
    for plan in plans:
        by_user.setdefault((plan.difficulty, plan.scene, plan.strategy), []).append(plan)
    for pair in by_user.values():
        assert sorted(p.policy for p in pair) == ["optimised", "straight"]
        first, second = (p.episodes(4) for p in pair)
        assert first == second and first[0].decoy is None
    wall, hard = by_user[("wall", 1, "over")][0], by_user[("hard", 1, "over")][0]
    assert wall.episodes(4) != hard.episodes(4)  # each kind of scene has its own users


def test_every_user_of_the_study_does_every_cell_with_the_same_noise():
    config = StudyConfig(scenes=2, modes=("none", "ramp:0.4:0.8:0.6"))
    plans = study_plans(config)
    assert len(plans) == 2 * 2 * 4 and sum(len(p.cells) for p in plans) == config.episodes
    episodes = plans[0].episodes(5)
    assert len({(e.goal, e.noise_seed, e.params) for e in episodes}) == 1
    # right, the user's change of mind (a decoy first), the robot made wrong toward the decoy
    assert [e.decoy is not None for e in episodes] == [False, False, True, True, False, False]
    assert [e.robot_wrong for e in episodes[4:]] == [episodes[2].decoy] * 2
    assert all(e.robot_wrong is None for e in episodes[:4])
    assert episodes[4].trial() == {"target": episodes[4].goal, "wrong": {"goal": episodes[2].decoy}}
    assert [p.trace_cell is not None for p in plans].count(True) == 1


def test_any_arbitration_the_services_accept_is_a_mode_and_nothing_else():
    StudyConfig(modes=("timid", "ramp:0.4:0.8:0.6:margin"))
    with pytest.raises(ValueError, match="unknown arbitration 'bold'"):
        StudyConfig(modes=("none", "bold"))
    with pytest.raises(ValueError, match="scenes must be at least 1"):
        StudyConfig(scenes=0)


class ScriptedRunner:
    """A runner that makes up each session's results: the orchestration alone."""

    def run(self, plans):
        for plan in reversed(plans):  # any order: the records come out sorted
            results = [
                EpisodeResult(mode == "aggressive", 10.0 + k, 0.5, 0.5, 1000)
                for k, (_, mode) in enumerate(plan.cells)
            ]
            yield SessionOutcome(plan, 4, results)


def test_the_orchestration_collects_every_runner_s_results_in_order():
    config = StudyConfig(scenes=1, modes=("none", "aggressive"), strategies=("direct", "axis"))
    result = run_study(config, ScriptedRunner())
    assert len(result.records) == config.episodes
    keys = [(r.difficulty, r.scene, r.strategy, r.condition, r.mode) for r in result.records]
    assert keys == sorted(keys)
    summary = summarize(result)
    assert summary["arbitration"]["easy"]["right"]["aggressive"]["success_rate"] == 1.0
    assert summary["arbitration"]["hard"]["wrong"]["none"]["success_rate"] == 0.0


def test_a_ramp_mode_runs_in_process():
    config = StudyConfig(
        scenes=1,
        modes=("ramp:0.4:0.8:0.6",),
        strategies=("direct",),
        difficulties=("easy",),
        workers=1,
    )
    result = run_study(config, InProcessRunner(workers=1))
    assert [r.mode for r in result.records] == ["ramp:0.4:0.8:0.6"] * 3
    assert all(r.result.ticks > 0 for r in result.records)


def test_the_summary_pairs_each_user_s_two_episodes():
    records = [
        record("wall", 0, "direct", "straight", True, 6.0),
        record("wall", 0, "direct", "optimised", True, 4.5),
        record("wall", 0, "axis", "straight", True, 5.0),
        record("wall", 0, "axis", "optimised", False, 40.0),  # a time-out: not in the times
    ]
    out = summarize_policies(records, scenes=1)
    assert "hard" not in out and out["scenes"] == 1
    cell = out["wall"]
    assert cell["straight"] == {"episodes": 2, "success_rate": 1.0, "time_s_mean": 5.5}
    assert cell["optimised"] == {"episodes": 2, "success_rate": 0.5, "time_s_mean": 4.5}
    assert cell["time_ratio_optimised/straight"] == pytest.approx(0.75)
    assert cell["time_ratio_median"] == pytest.approx(0.75)
    assert [p["strategy"] for p in cell["pairs"]] == ["direct", "axis"]
    assert cell["pairs"][1]["optimised_s"] == 40.0 and not cell["pairs"][1]["optimised_success"]


def test_the_p_comparison_plot(tmp_path):
    from sim.report import plot_p_comparison

    records = [
        record("wall", 0, s, p, s == "direct", 5.0 + k)
        for k, s in enumerate(("direct", "axis"))
        for p in ("straight", "optimised")
    ]
    path = plot_p_comparison(summarize_policies(records, scenes=1), tmp_path / "p.png")
    assert path.read_bytes()[:4] == b"\x89PNG"


def test_the_paired_ratio_has_its_mean_with_an_interval_its_median_and_failures_apart(tmp_path):
    from sim.report import format_p_comparison, paired_ratios, plot_p_comparison

    times = [(6.0, 4.5), (5.0, 5.0), (8.0, 4.0), (4.0, 8.0), (5.0, 40.0)]  # the last: a failure
    records = [
        record("wall", k, "direct", p, (k, p) != (4, "optimised"), t)  # a user per scene
        for k, pair in enumerate(times)
        for p, t in zip(("straight", "optimised"), pair, strict=True)
    ]
    cell = summarize_policies(records, scenes=5)["wall"]
    stats = paired_ratios(cell["pairs"])
    ratios = [0.75, 1.0, 0.5, 2.0]
    assert stats["ratio_n"] == 4 and stats["failed_pairs"] == 1
    assert stats["failed"] == {"straight": 0, "optimised": 1}
    assert stats["mean_ratio"] == pytest.approx(np.mean(ratios))
    assert stats["mean_ratio"] == pytest.approx(cell["time_ratio_optimised/straight"])
    assert stats["median_ratio"] == pytest.approx(np.median(ratios))
    low, high = stats["ratio_ci"]
    assert low < stats["mean_ratio"] < high and paired_ratios(cell["pairs"]) == stats  # seeded
    text = format_p_comparison(summarize_policies(records, scenes=5))
    assert f"mean 1.062 [{low:.3f}, {high:.3f}], median 0.875 (n=4)" in text
    assert "1 pair with a failure left out" in text
    few = paired_ratios(cell["pairs"][:2])
    assert few["ratio_n"] == 2 and few["ratio_ci"] is None and few["mean_ratio"] == 0.875
    none = paired_ratios(cell["pairs"][4:])
    assert none["mean_ratio"] is None and none["median_ratio"] is None
    path = plot_p_comparison(summarize_policies(records, scenes=5), tmp_path / "p.png")
    assert path.read_bytes()[:4] == b"\x89PNG"


def test_fig3_says_which_episode_it_shows():
    from sim.episode import Trace
    from sim.report import trace_title
    from sim.study import StudyResult

    trace = Trace(*(np.zeros(1) for _ in range(4)), scene=None, goal=0)
    shown = record("easy", 0, "axis", "straight", True, 5.0)
    shown = replace(shown, mode="none", result=replace(shown.result, trace=trace))
    other = record("easy", 0, "direct", "straight", True, 5.0)
    title = trace_title(StudyResult(StudyConfig(), [other, shown], trace))
    assert title == "easy task, axis user, right prediction, arbitration none, straight P"


def test_the_services_check_compares_each_user_s_own_episodes():
    from sim.study import compare_records

    study = replace(record("hard", 0, "direct", "straight", True, 3.0), user="sim-hard-0-direct")
    p_user = record("hard", 0, "direct", "straight", True, 4.0)  # the same cell, another user
    assert compare_records([study, p_user], [study, p_user]) == {
        "episodes": 2,
        "same": 2,
        "different": [],
    }
    slower = replace(p_user, result=replace(p_user.result, ticks=401, time_s=4.01))
    check = compare_records([study, p_user], [study, slower])
    assert check["same"] == 1 and check["different"][0]["got"][1] == 401


def test_hindsight_is_paired_with_aggressive_per_user_and_judged_by_the_issue_s_targets():
    config = StudyConfig(scenes=3, modes=("timid", "aggressive", "hindsight"), workers=1)
    records = []
    for d in config.difficulties:
        for scene in range(3):
            for condition in ("right", "wrong"):
                for mode, time_s, effort in (
                    ("timid", 9.0, 0.9),
                    ("aggressive", 6.0 + scene, 0.6),
                    ("hindsight", 5.0 + scene, 0.4),
                ):
                    result = EpisodeResult(True, time_s, 1.0, 0.0, 100, input_integral=effort)
                    records.append(
                        EpisodeRecord(
                            "u", d, scene, "direct", condition, mode, "straight", 4, result
                        )
                    )
    summary = summarize(StudyResult(config, records))
    cell = summary["paired"]["hindsight_minus_aggressive"]["hard"]["right"]
    assert cell["pairs"] == 3 and cell["completed"] == {"hindsight": 3, "aggressive": 3}
    assert cell["time_s"]["mean"] == pytest.approx(-1.0)
    assert cell["time_s"]["ci95"] == pytest.approx([-1.0, -1.0])
    assert cell["input_integral"]["mean"] == pytest.approx(-0.2)
    assert cell["both_completed"]["pairs"] == 3
    assert cell["both_completed"]["time_s"]["mean"] == pytest.approx(-1.0)
    targets = summary["targets"]
    assert targets["hard_right_hindsight/aggressive_time<=1"]["met"]
    assert targets["hard_right_hindsight/aggressive_input<=0.8"]["value"] == pytest.approx(2 / 3)
    assert targets["easy_right_hindsight/timid_input<1"]["met"]
    assert targets["hindsight_success>=aggressive_every_cell"]["value"] == 0.0
