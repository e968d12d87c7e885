"""A participant's trials from a protocol (study/protocol.py): the between-subject levels they
are assigned, their blocks in counterbalanced order, each block's trials and what is asked
after it. The same protocol and participant number always give the same schedule.

Assignment and order, for participant number k (0, 1, 2, ... in the order they enrol):
- between-subject factors: their level combinations in turn, k mod the number of them (so
  groups stay the same size);
- within each phase (its `set` levels held over the rest), the blocks (the level
  combinations of `blocks_by`) and, inside each block, the cells (the combinations of the
  phase's other factors) are ordered by row
  r = k // groups of: `latin`, a balanced Latin square (Williams: each condition follows
  each other once; n rows for n even, 2n for n odd, the second n the first reversed); `full`,
  every permutation in turn (n! rows, lexicographic); `fixed`, the order listed.
- a cell has one trial per scene seed, in the order listed; a phase's practice trials come
  first, under its first cell's conditions with the prediction right, on seeds
  PRACTICE_SEED + 0, 1, ...
- a trial's target is `targets[i]` for its seed's place i, or drawn from (the protocol's
  seed, the scene seed), so every participant and every cell has the same target on the
  same task; the runner takes it modulo the scene's goals. A robot-wrong trial's wrong goal
  is drawn alike from a second stream, and is never the target. In a probe phase the k-th
  cell (in the order the levels are listed) takes the draw plus k: the motions of one scene
  go to different objects, so no probe is recognised from an earlier one to the same goal.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np

from study.protocol import Phase, Protocol

PRACTICE_SEED = 900_000


@dataclass(frozen=True)
class Trial:
    phase: str
    block: int  # the block's place in the phase's order (practice trials: 0, before it)
    practice: bool
    seed: int  # the scene's
    conditions: dict[str, str]  # every factor's level: the phase's, the between ones, defaults
    target_draw: int  # the target is this modulo the scene's goals
    wrong_draw: int  # a robot-wrong trial's wrong goal: see `wrong_goal`
    timeout_s: float
    task: str
    target_told: bool
    queries: int = 0  # a guess trial's: the snippets the learner asks about

    def target(self, goals: int) -> int:
        return self.target_draw % goals

    def wrong_goal(self, goals: int) -> int:
        """Another goal than the target (the robot's, in a `correctness = "wrong"` trial)."""
        if goals < 2:
            raise ValueError("a scene with one goal cannot be made wrong")
        return (self.target(goals) + 1 + self.wrong_draw % (goals - 1)) % goals


@dataclass(frozen=True)
class Block:
    phase: str
    index: int  # its place in the phase's order
    levels: dict[str, str]  # the block's own factors' levels (empty: the phase is one block)
    trials: tuple[Trial, ...]
    questionnaire: tuple[str, ...]
    break_s: float


def between_groups(protocol: Protocol) -> list[dict[str, str]]:
    """Every combination of the between-subject factors' levels, in assignment order."""
    factors = protocol.between
    return [
        dict(zip((f.name for f in factors), combo, strict=True))
        for combo in itertools.product(*(f.levels for f in factors))
    ]


def group_of(protocol: Protocol, participant: int) -> dict[str, str]:
    """Participant number `participant`'s between-subject levels."""
    groups = between_groups(protocol)
    return groups[participant % len(groups)]


def schedule(protocol: Protocol, participant: int) -> list[Block]:
    """Participant number `participant`'s blocks, every phase in turn."""
    if participant < 0:
        raise ValueError(f"a participant number is 0 or more, got {participant}")
    row = participant // len(between_groups(protocol))
    fixed = {**protocol.defaults, **group_of(protocol, participant)}
    return [b for phase in protocol.phases for b in _phase_blocks(protocol, phase, fixed, row)]


def _phase_blocks(protocol: Protocol, phase: Phase, fixed: dict, row: int) -> list[Block]:
    fixed = {**fixed, **phase.levels}
    levels = {name: protocol.factors[name].levels for name in phase.factors}
    block_factors = [f for f in phase.factors if f in phase.blocks_by]
    cell_factors = [f for f in phase.factors if f not in phase.blocks_by]
    blocks = ordered(_combinations(levels, block_factors), phase.order, row)
    listed = _combinations(levels, cell_factors)
    cells = ordered(listed, phase.order, row)
    out = []
    for index, block_levels in enumerate(blocks):
        trials = []
        if index == 0:
            first = {**fixed, **block_levels, **cells[0], "correctness": "right"}
            trials += [
                _trial(protocol, phase, 0, True, PRACTICE_SEED + j, None, first)
                for j in range(phase.practice)
            ]
        for cell in cells:
            conditions = {**fixed, **block_levels, **cell}
            shift = listed.index(cell) if phase.task == "probe" else 0
            trials += [
                _trial(protocol, phase, index, False, seed, place, conditions, shift)
                for place, seed in enumerate(phase.seeds)
            ]
        asked = phase.questionnaire
        out.append(Block(phase.name, index, block_levels, tuple(trials), asked, phase.break_s))
    return out


def _combinations(levels: dict[str, tuple[str, ...]], names: list[str]) -> list[dict[str, str]]:
    return [
        dict(zip(names, combo, strict=True))
        for combo in itertools.product(*(levels[n] for n in names))
    ]


def _trial(
    protocol, phase: Phase, block: int, practice: bool, seed: int, place, conditions, shift=0
):
    draws = np.random.default_rng([protocol.seed, seed]).integers(0, 2**31, size=2)
    target = int(draws[0]) if phase.targets is None or place is None else phase.targets[place]
    target += shift
    return Trial(
        phase.name,
        block,
        practice,
        seed,
        dict(conditions),
        target,
        int(draws[1]),
        phase.timeout_s,
        phase.task,
        phase.target == "told",
        phase.queries if phase.task == "guess" else 0,
    )


def ordered(items: list, order: str, row: int) -> list:
    """`items` in the order row `row` of the counterbalancing scheme gives them."""
    n = len(items)
    if order == "fixed" or n <= 1:
        return list(items)
    if order == "full":
        return list(_permutation(n, row % math.factorial(n), items))
    return [items[i] for i in williams_row(n, row)]


def williams_row(n: int, row: int) -> list[int]:
    """Row `row` of a balanced Latin square of n conditions (repeating every n rows for n
    even, 2n for n odd)."""
    first = [0]
    low, high = 1, n - 1
    while len(first) < n:
        first.append(low)
        low += 1
        if len(first) < n:
            first.append(high)
            high -= 1
    rows = n if n % 2 == 0 else 2 * n
    r = row % rows
    sequence = [(c + r) % n for c in first]
    return sequence[::-1] if r >= n else sequence


def _permutation(n: int, index: int, items: list):
    """The index-th permutation of items, lexicographic."""
    pool = list(range(n))
    for place in range(n, 0, -1):
        step = math.factorial(place - 1)
        yield items[pool.pop(index // step)]
        index %= step
