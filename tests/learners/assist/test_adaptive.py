import itertools

import numpy as np
import pytest

from learners.assist.adaptive import (
    A_MAX,
    ALPHA_CAP,
    TrackRecord,
    adaptive_arbitration,
    aggressiveness,
    task_difficulty,
)
from learners.assist.arbitration import ARBITRATION_MODES
from sim.scenes import make_scene


def test_a_scene_with_a_wall_in_the_way_is_harder_than_an_open_one():
    for seed in range(3):
        easy, wall = (
            task_difficulty(make_scene(seed, "easy")),
            task_difficulty(make_scene(seed, "wall")),
        )
        assert easy.blocked == 0.0 and wall.blocked > 0.5
        assert 0.0 <= easy.value < wall.value <= 1.0


def record(right: float, settled_at: float, wrong: float, episodes: int = 10) -> TrackRecord:
    r = TrackRecord()
    for _ in range(episodes):
        r = r.updated(right, settled_at, wrong)
    return r


def test_aggressiveness_is_monotone_in_difficulty_and_the_record():
    grid = np.linspace(0.0, 1.0, 6)
    for right, settled, wrong in itertools.product(grid, grid, grid):
        base = record(right, settled, wrong)
        values = [aggressiveness(d, base) for d in grid]
        assert all(a <= b for a, b in itertools.pairwise(values))  # harder: bolder
        d = 0.5
        assert aggressiveness(d, record(min(1, right + 0.2), settled, wrong)) >= aggressiveness(
            d, base
        )
        assert aggressiveness(d, record(right, min(1, settled + 0.2), wrong)) <= aggressiveness(
            d, base
        )
        assert aggressiveness(d, record(right, settled, min(1, wrong + 0.2))) <= aggressiveness(
            d, base
        )


def test_the_choice_runs_from_timid_past_aggressive_and_says_what_it_chose():
    easy_and_wrong = adaptive_arbitration(0.0, record(0.2, 0.9, 0.5))
    timid = ARBITRATION_MODES["timid"]
    assert (easy_and_wrong.low, easy_and_wrong.high, easy_and_wrong.alpha_max) == pytest.approx(
        (timid.low, timid.high, timid.alpha_max)
    )
    hard_and_right = adaptive_arbitration(1.0, record(1.0, 0.0, 0.0))
    bold = ARBITRATION_MODES["aggressive"]
    assert hard_and_right.low < bold.low and hard_and_right.high < bold.high
    assert bold.alpha_max < hard_and_right.alpha_max == ALPHA_CAP < 1.0  # the user can push back
    assert hard_and_right.name == "adaptive:0.150:0.550:0.950"


def test_the_members_stay_within_the_documented_bounds_and_all_yield():
    grid = np.linspace(0.0, 1.0, 5)
    confidences = np.linspace(0.0, 1.0, 101)
    timid, bold = ARBITRATION_MODES["timid"], ARBITRATION_MODES["aggressive"]
    boldest = adaptive_arbitration(1.0, record(1.0, 0.0, 0.0))
    for d, right, settled, wrong in itertools.product(grid, grid, grid, grid):
        member = adaptive_arbitration(d, record(right, settled, wrong))
        assert member.yields
        assert 0.15 - 1e-9 <= member.low <= 0.6 and 0.55 - 1e-9 <= member.high <= 1.0
        assert 0.4 <= member.alpha_max <= ALPHA_CAP
        for c in confidences:  # from timid to the boldest member, never past it
            assert timid.alpha(c) - 1e-9 <= member.alpha(c) <= boldest.alpha(c) + 1e-9
    # the boldest leads more than aggressive at every confidence; a full record on the
    # easiest task is past aggressive already
    assert all(boldest.alpha(c) >= bold.alpha(c) for c in confidences)
    assert aggressiveness(0.0, record(1.0, 0.0, 0.0, episodes=30)) > 1.0
    assert max(aggressiveness(d, record(1.0, 0.0, 0.0)) for d in grid) == pytest.approx(A_MAX)


def test_the_record_starts_neutral_moves_with_each_episode_and_refuses_nonsense():
    fresh = TrackRecord()
    once = fresh.updated(1.0, 0.0, 0.0)
    assert once.episodes == 1 and fresh.right < once.right < 1.0  # the prior still counts
    assert record(1.0, 0.0, 0.0, episodes=30).right == pytest.approx(1.0, abs=1e-3)
    with pytest.raises(ValueError):
        fresh.updated(float("nan"), 0.0, 0.0)
    with pytest.raises(ValueError):
        fresh.updated(0.5, 1.5, 0.0)
