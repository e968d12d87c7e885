import itertools
import math
from collections import Counter
from pathlib import Path

import pytest

from study.design import PRACTICE_SEED, ordered, schedule, williams_row
from study.protocol import load, parse

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"


@pytest.mark.parametrize("n", [2, 3, 4, 5, 6])
def test_a_balanced_latin_square_has_each_condition_once_per_place_and_after_each_other(n):
    rows = [williams_row(n, r) for r in range(n if n % 2 == 0 else 2 * n)]
    for row in rows:
        assert sorted(row) == list(range(n))
    for place in range(n):  # each condition equally often in each place
        assert len(set(Counter(row[place] for row in rows).values())) == 1
    follows = Counter((a, b) for row in rows for a, b in itertools.pairwise(row))
    assert set(follows) == {(a, b) for a in range(n) for b in range(n) if a != b}
    assert len(set(follows.values())) == 1  # each ordered pair equally often
    assert williams_row(n, len(rows)) == rows[0]


def test_full_counterbalancing_walks_every_permutation():
    items = ["a", "b", "c"]
    seen = [tuple(ordered(items, "full", r)) for r in range(math.factorial(3))]
    assert sorted(seen) == sorted(itertools.permutations(items))
    assert ordered(items, "fixed", 5) == items


def test_the_fig2_study_gives_each_participant_every_cell_on_the_same_tasks():
    protocol = load(EXAMPLES / "fig2.toml")
    first_blocks = Counter()
    for k in range(8):
        blocks = schedule(protocol, k)
        assert len(blocks) == 4 and all(b.questionnaire for b in blocks)
        trials = [t for b in blocks for t in b.trials]
        practice = [t for t in trials if t.practice]
        assert [t.seed for t in practice] == [PRACTICE_SEED, PRACTICE_SEED + 1]
        cells = Counter(
            (t.conditions["mode"], t.conditions["difficulty"], t.conditions["correctness"])
            for t in trials
            if not t.practice
        )
        assert len(cells) == 8 and set(cells.values()) == {3}
        for block in blocks:  # a block holds its own levels, and both modes to compare
            main = [t for t in block.trials if not t.practice]
            assert {t.conditions["difficulty"] for t in main} == {block.levels["difficulty"]}
            assert {t.conditions["mode"] for t in main} == {"timid", "aggressive"}
        first_blocks[tuple(blocks[0].levels.values())] += 1
    assert len(first_blocks) == 4 and set(first_blocks.values()) == {2}  # counterbalanced
    # the same task has the same target in every cell and for every participant
    trials = [t for k in range(3) for b in schedule(protocol, k) for t in b.trials]
    targets = {(t.seed, t.target_draw) for t in trials}
    assert len({seed for seed, _ in targets}) == len(targets)


def test_between_subject_groups_alternate_and_each_gets_every_order():
    protocol = load(EXAMPLES / "training.toml")
    groups = [schedule(protocol, k)[1].trials[0].conditions["feedback"] for k in range(4)]
    assert groups == ["on", "off", "on", "off"]
    for k in range(4):  # the tests are the same probes, without feedback, for everyone
        pre, train, post = schedule(protocol, k)
        assert [t.seed for t in pre.trials if not t.practice] == [t.seed for t in post.trials]
        assert [t.target(6) for t in pre.trials if not t.practice] == [0, 1, 2, 3]
        assert {t.conditions["feedback"] for t in pre.trials + post.trials} == {"off"}
        assert {t.conditions["mode"] for t in train.trials} == {"none"}


def test_a_wrong_goal_is_never_the_target():
    protocol = load(EXAMPLES / "fig2.toml")
    for block in schedule(protocol, 0):
        for trial in block.trials:
            for goals in (2, 3, 5, 7):
                assert 0 <= trial.wrong_goal(goals) < goals
                assert trial.wrong_goal(goals) != trial.target(goals)


def test_a_participant_number_is_not_negative():
    protocol = parse(
        {
            "name": "s",
            "title": "t",
            "consent": "c",
            "factors": {"mode": {"levels": ["timid", "aggressive"]}},
            "phase": [{"name": "p", "seeds": [1]}],
        }
    )
    with pytest.raises(ValueError, match="0 or more"):
        schedule(protocol, -1)


def test_a_probe_phase_sends_each_motion_of_a_scene_to_another_object():
    protocol = parse(
        {
            "name": "leg",
            "title": "t",
            "consent": "c",
            "factors": {"motion": {"levels": ["predictable", "legible"]}},
            "phase": [{"name": "test", "task": "probe", "seeds": [5, 6, 7]}],
        }
    )
    for participant in range(4):
        (block,) = schedule(protocol, participant)
        by_seed: dict = {}
        for trial in block.trials:
            by_seed.setdefault(trial.seed, {})[trial.conditions["motion"]] = trial.target(3)
        for targets in by_seed.values():
            assert targets["predictable"] != targets["legible"]
        if participant == 0:
            first = by_seed
        assert by_seed == first  # every participant gets the same probes
