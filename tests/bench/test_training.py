import numpy as np
import pytest

from bench.training import (
    ARMS,
    TrainingConfig,
    jobs,
    report,
    run_user,
    scrambled,
    shown,
    summarize,
)
from protocols.messages import MOTIONS, TIP_KINDS
from sim.learning_users import sample_learning_user

TINY = TrainingConfig(users=1, stubborn=1, episodes=3, pretest=1, workers=1)
CLEAR = {"tip_kind": "clear", "attribution": None}


def late(motion: str) -> dict:
    return {"tip_kind": "late", "attribution": {"motion": motion, "wrong_goal": 2}}


def test_the_wrong_coach_draws_the_tip_and_the_motion_from_all_a_report_can_say():
    report = {**late("y"), "goal": 1}
    drawn = [scrambled(report, np.random.default_rng([0, k])) for k in range(80)]
    assert {d["tip_kind"] for d in drawn} == set(TIP_KINDS)
    assert {d["attribution"]["motion"] for d in drawn} == set(MOTIONS)
    assert all(d["goal"] == 1 and d["attribution"]["wrong_goal"] == 2 for d in drawn)
    assert scrambled(CLEAR, np.random.default_rng(4)) == scrambled(CLEAR, np.random.default_rng(4))
    assert report == {**late("y"), "goal": 1}  # the real report is left as it was


def final_style(arm: str, seed: int) -> dict:
    """12 episodes of a toy task in which only y misleads: the coach says `late`, naming y,
    while any y is left in the style played, and each unit of y left costs 4 s."""
    user = sample_learning_user("axis", 1.0, np.random.default_rng(seed))
    coach = np.random.default_rng([seed, 1])
    for _ in range(12):
        played = user.playing()["y"]
        report = late("y") if played > 0 else CLEAR
        user.learn(4.0 + 4.0 * played, 0.4, shown(arm, report, coach))
    return user.style


def test_the_real_coach_spreads_what_misleads_and_the_wrong_one_or_none_far_less():
    mean_y = {
        arm: float(np.mean([final_style(arm, seed)["y"] for seed in range(200)])) for arm in ARMS
    }
    assert mean_y["with"] < 0.1
    for arm in ("wrong_coaching", "without"):
        assert 1.0 - mean_y[arm] < 0.5 * (1.0 - mean_y["with"])
    assert final_style("with", 0)["x"] == final_style("with", 0)["z"] == 1.0  # only y named


@pytest.mark.slow
def test_the_arms_are_paired_and_stubborn_users_run_the_loop_without_moving():
    results = [run_user(job) for job in jobs(TINY)]
    for r in results:
        # before anything is learned every arm plays the same episode
        assert len({r["arms"][arm]["tc"][0] for arm in ARMS}) == 1
        assert len({r["arms"][arm]["times"][0] for arm in ARMS}) == 1
    stubborn = results[-1]
    assert stubborn["adaptability"] == 0.0
    for arm in ARMS:
        assert stubborn["arms"][arm]["styles"] == [1.0] * TINY.episodes
    assert stubborn["arms"]["without"]["trials"] == TINY.episodes  # a blind change after each
    figures = summarize(results, TINY)
    changes = figures["stubborn"]["tc_change"]
    assert changes["with"] == changes["wrong_coaching"] == changes["without"]
    assert figures["stubborn"]["changes_tried"]["without"] == TINY.episodes
    for per_arm in (figures["post_tc"], figures["final_time_s"], figures["curves"]["tc"]):
        assert set(per_arm) == set(ARMS)
    gains = figures["post_tc_gain_over"]
    assert set(gains) == {"wrong_coaching", "without"}
    for arm, gain in gains.items():  # one user: the interval is the difference itself
        difference = figures["post_tc"][arm] - figures["post_tc"]["with"]
        assert gain["mean"] == pytest.approx(difference) and gain["ci95"] == [gain["mean"]] * 2
    lines = report(figures)
    per_arm_lines = [line for line in lines if not line.startswith(("ratio", "post-test t_c gain"))]
    assert len(per_arm_lines) == 4
    assert all(f"{arm} " in line for arm in ARMS for line in per_arm_lines)
