"""A study's protocol file (TOML): its factors, phases, trials, order and questionnaires,
read and checked with errors that say where and what (issue 28). docs/study.md is the
format's reference; examples/ holds a runnable protocol of each of the abstract's studies.

    name = "fig2"
    title = "Timid and aggressive assistance"
    consent = "..."                      # shown on the consent screen, agreed to before anything
    [factors.mode]                       # a factor: its levels and how they are assigned
    levels = ["timid", "aggressive"]
    assignment = "within"                # every participant does every level ("between": one)
    [[phase]]                            # the parts every participant goes through, in order
    name = "main"
    seeds = [11, 12, 13]                 # a scene per trial of each cell: the same tasks per cell
    blocks_by = ["difficulty"]           # a block per level; the other factors vary inside it
    order = "latin"                      # blocks and cells counterbalanced across participants
    questionnaire = ["preference", "tlx", "trust", "free_text"]   # after each block
    set = { feedback = "off" }           # factors held at a level in this phase

Nothing here runs a trial: study/design.py turns a protocol and a participant into the
participant's trials.
"""

from __future__ import annotations

import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from learners.assist.arbitration import check_spec
from protocols.messages import MAX_GUESS_QUERIES, POLICIES, PROBE_MOTIONS, SCENE_KINDS

# every factor a protocol may name, with the levels it may take (mode: any arbitration spec)
FACTOR_LEVELS: dict[str, tuple[str, ...] | None] = {
    "mode": None,  # an arbitration spec: none, timid, aggressive, ramp:..., adaptive, hindsight
    "policy": POLICIES,
    "difficulty": tuple(k for k in SCENE_KINDS if k != "legibility"),
    "correctness": ("right", "wrong"),  # wrong: the robot made wrong (learners/intent/scripted.py)
    "feedback": ("on", "off"),  # the user-training feedback after each episode
    "belief": ("sparse", "full", "hidden"),  # what the page shows of the robot's belief
    "motion": PROBE_MOTIONS,  # a probe phase's motions: predictable, or legible for the
    # participant's observer model as learned in the study's guess phases
}
DEFAULTS = {
    "mode": "timid",
    "policy": "straight",
    "difficulty": "easy",
    "correctness": "right",
    "feedback": "off",
    "belief": "sparse",
    "motion": "predictable",
}
ASSIGNMENTS = ("within", "between")
# drive the arm to a target; guess the goal of the legibility learner's snippets (it learns
# from each answer); watch a held-out probe motion to the trial's target and say when sure
TASKS = ("teleop", "guess", "probe")
ORDERS = ("latin", "full", "fixed")
INSTRUMENTS = ("preference", "tlx", "trust", "free_text")
TARGETS = ("told", "withheld")
NAME = re.compile(r"^[a-z0-9][a-z0-9_-]{0,39}$")
MAX_TRIALS = 500  # per participant: a typo's 10,000 trials is refused, not scheduled


class ProtocolFileError(ValueError):
    """A protocol file that cannot be run, with where in it and why."""


@dataclass(frozen=True)
class Factor:
    name: str
    levels: tuple[str, ...]
    assignment: str


@dataclass(frozen=True)
class Phase:
    """A part of the study every participant goes through: its task, the factors that vary
    in it, its trials (one per scene seed for each cell, after `practice` ones), how its
    blocks are made and ordered, and what is asked after each block."""

    name: str
    task: str
    factors: tuple[str, ...]
    seeds: tuple[int, ...]
    practice: int
    timeout_s: float
    blocks_by: tuple[str, ...]
    order: str
    break_s: float
    questionnaire: tuple[str, ...]
    target: str
    targets: tuple[int, ...] | None  # per seed, the target's index (mod the scene's goals)
    levels: dict[str, str]  # factors held at a level in this phase (over between and defaults)
    queries: int = 10  # a guess trial's: how many snippets the learner asks about


@dataclass(frozen=True)
class WrongScript:
    """How the robot is made wrong in a `correctness = "wrong"` trial (docs/protocol.md)."""

    until: float = 0.6
    bias: float = 4.0


@dataclass(frozen=True)
class Protocol:
    name: str
    title: str
    consent: str
    seed: int
    factors: dict[str, Factor]
    defaults: dict[str, str]
    phases: tuple[Phase, ...]
    wrong: WrongScript = field(default_factory=WrongScript)
    source: str = ""  # the file it was read from

    @property
    def between(self) -> tuple[Factor, ...]:
        return tuple(f for f in self.factors.values() if f.assignment == "between")


def load(path: str | Path) -> Protocol:
    """Read and check a protocol file (ProtocolFileError naming the file, the place and why)."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise ProtocolFileError(f"{path}: cannot be read ({exc.strerror or exc})") from None
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ProtocolFileError(f"{path}: not TOML: {exc}") from None
    try:
        return parse(raw, source=str(path))
    except ProtocolFileError as exc:
        raise ProtocolFileError(f"{path}: {exc}") from None


def parse(raw: dict, source: str = "") -> Protocol:
    """A protocol from a TOML document's table (ProtocolFileError saying where and why)."""
    top = _Table(raw, "")
    name = top.string("name")
    if not NAME.match(name):
        raise ProtocolFileError(
            f"name {name!r}: lower-case letters, digits, '-' and '_', at most 40, "
            "starting with a letter or digit"
        )
    title = top.string("title")
    consent = top.string("consent")
    seed = top.integer("seed", default=0, low=0)
    factors = _factors(top.table("factors"))
    defaults = _defaults(top.table("defaults", default={}), factors)
    wrong_table = top.table("wrong", default={})
    wrong = WrongScript(
        until=wrong_table.number("until", default=0.6, low=0.01, high=1.0),
        bias=wrong_table.number("bias", default=4.0, low=0.1, high=50.0),
    )
    wrong_table.done()
    phases = top.list_of_tables("phase")
    if not phases:
        raise ProtocolFileError("no [[phase]]: a study needs at least one")
    parsed = tuple(_phase(p, factors) for p in phases)
    names = [p.name for p in parsed]
    if len(set(names)) != len(names):
        raise ProtocolFileError(f"phase names must differ, got {names}")
    top.done()
    protocol = Protocol(name, title, consent, seed, factors, defaults, parsed, wrong, source)
    used = {f for p in parsed for f in p.factors}
    for factor in factors.values():
        if factor.name not in used and factor.assignment == "within":
            raise ProtocolFileError(f"factors.{factor.name} varies in no phase")
    return protocol


def _factors(table: _Table) -> dict[str, Factor]:
    out = {}
    for name in table.names():
        if name not in FACTOR_LEVELS:
            raise ProtocolFileError(
                f"factors.{name}: unknown factor; choose from {', '.join(FACTOR_LEVELS)}"
            )
        spec = table.table(name)
        levels = tuple(spec.strings("levels"))
        if len(levels) < 2:
            raise ProtocolFileError(f"factors.{name}.levels: a factor needs two levels or more")
        if len(set(levels)) != len(levels):
            raise ProtocolFileError(f"factors.{name}.levels: a level is listed twice")
        for level in levels:
            _check_level(name, level, f"factors.{name}.levels")
        assignment = spec.choice("assignment", ASSIGNMENTS, default="within")
        spec.done()
        out[name] = Factor(name, levels, assignment)
    table.done()
    if not out:
        raise ProtocolFileError("factors: a study needs at least one factor")
    return out


def _defaults(table: _Table, factors: dict[str, Factor]) -> dict[str, str]:
    return {
        **DEFAULTS,
        **_levels(table, "defaults", factors, "a factor of the study has no default"),
    }


def _levels(table: _Table, where: str, refused, why: str) -> dict[str, str]:
    """A table of factor -> level (`defaults`, a phase's `set`), each checked; a factor in
    `refused` is refused, saying `why`."""
    out = {}
    for name in table.names():
        if name not in FACTOR_LEVELS:
            raise ProtocolFileError(
                f"{where}.{name}: unknown factor; choose from {', '.join(FACTOR_LEVELS)}"
            )
        if name in refused:
            raise ProtocolFileError(f"{where}.{name}: {why}")
        out[name] = table.string(name)
        _check_level(name, out[name], f"{where}.{name}")
    table.done()
    return out


def _check_level(factor: str, level: str, where: str) -> None:
    allowed = FACTOR_LEVELS[factor]
    if allowed is None:
        try:
            check_spec(level)
        except ValueError as exc:
            raise ProtocolFileError(f"{where}: {exc}") from None
    elif level not in allowed:
        raise ProtocolFileError(
            f"{where}: {level!r} is not a level of {factor}; choose from {', '.join(allowed)}"
        )


def _phase(table: _Table, factors: dict[str, Factor]) -> Phase:
    name = table.string("name")
    where = f"phase {name!r}"
    if not NAME.match(name):
        raise ProtocolFileError(f"{where}: name as a study's name (letters, digits, - and _)")
    table.where = ""  # its keys' errors are prefixed with the phase's name below
    try:
        task = table.choice("task", TASKS, default="teleop")
        within = [f.name for f in factors.values() if f.assignment == "within"]
        varying = tuple(table.strings("factors", default=within))
        for factor in varying:
            if factor not in factors:
                raise ProtocolFileError(f"factors: {factor!r} is not a factor of the study")
            if factors[factor].assignment == "between":
                raise ProtocolFileError(
                    f"factors: {factor!r} is between participants: each has one level"
                )
        seeds = tuple(table.integers("seeds", low=0))
        if not seeds:
            raise ProtocolFileError("seeds: at least one scene seed (a trial per seed per cell)")
        targets = table.integers("targets", default=None, low=0)
        if targets is not None and len(targets) != len(seeds):
            raise ProtocolFileError(f"targets: one per seed ({len(seeds)}), got {len(targets)}")
        practice = table.integer("practice", default=0, low=0, high=20)
        timeout_s = table.number("timeout_s", default=40.0, low=1.0, high=600.0)
        blocks_by = tuple(table.strings("blocks_by", default=[]))
        for factor in blocks_by:
            if factor not in varying:
                raise ProtocolFileError(
                    f"blocks_by: {factor!r} does not vary in this phase ({', '.join(varying)})"
                )
        order = table.choice("order", ORDERS, default="latin")
        break_s = table.number("break_s", default=0.0, low=0.0, high=3600.0)
        questionnaire = tuple(table.strings("questionnaire", default=[]))
        for instrument in questionnaire:
            if instrument not in INSTRUMENTS:
                raise ProtocolFileError(
                    f"questionnaire: unknown {instrument!r}; choose from {', '.join(INSTRUMENTS)}"
                )
        if "preference" in questionnaire and "mode" not in varying:
            raise ProtocolFileError("questionnaire: a preference needs modes to choose between")
        watched = task != "teleop"  # the goal is the answer asked for: never told
        target = table.choice("target", TARGETS, default="withheld" if watched else "told")
        if watched and target == "told":
            raise ProtocolFileError("target: a guess or probe phase asks for the goal: withheld")
        queries = table.integer("queries", default=10, low=1, high=MAX_GUESS_QUERIES)
        if "queries" in table.raw and task != "guess":
            raise ProtocolFileError("queries: only a guess phase asks the learner's queries")
        levels = _levels(table.table("set", default={}), "set", varying, "it varies in this phase")
        if "motion" in varying and task != "probe":
            raise ProtocolFileError("factors: motion varies only in a probe phase")
        table.done()
    except ProtocolFileError as exc:
        raise ProtocolFileError(f"{where}: {exc}") from None
    cells = 1
    for factor in varying:
        cells *= len(factors[factor].levels)
    if cells * len(seeds) + practice > MAX_TRIALS:
        raise ProtocolFileError(
            f"{where}: {cells} cells x {len(seeds)} seeds + {practice} practice trials is more "
            f"than {MAX_TRIALS} per participant"
        )
    return Phase(
        name,
        task,
        varying,
        seeds,
        practice,
        timeout_s,
        blocks_by,
        order,
        break_s,
        questionnaire,
        target,
        None if targets is None else tuple(targets),
        levels,
        queries,
    )


_REQUIRED = object()  # a key's default: there is none, the key must be given


class _Table:
    """A TOML table read key by key, each value checked, with the path to it in errors;
    `done()` refuses the keys nobody read (a typo should not pass silently)."""

    def __init__(self, raw, where: str):
        if not isinstance(raw, dict):
            raise ProtocolFileError(f"{where or 'the file'} must be a table")
        self.raw, self.where, self.read = raw, where, set()

    def _path(self, key: str) -> str:
        return f"{self.where}.{key}" if self.where else key

    def names(self) -> list[str]:
        self.read.update(self.raw)
        return list(self.raw)

    def _get(self, key: str, default, kind: str):
        self.read.add(key)
        if key not in self.raw:
            if default is _REQUIRED:
                raise ProtocolFileError(f"{self._path(key)}: missing ({kind})")
            return default, False
        return self.raw[key], True

    def string(self, key: str, default=_REQUIRED) -> str:
        value, given = self._get(key, default, "a string")
        if given and not (isinstance(value, str) and value.strip()):
            raise ProtocolFileError(f"{self._path(key)}: must be a non-empty string")
        return value

    def choice(self, key: str, choices: tuple[str, ...], default: str) -> str:
        value = self.string(key, default)
        if value not in choices:
            raise ProtocolFileError(
                f"{self._path(key)}: {value!r}; choose from {', '.join(choices)}"
            )
        return value

    def integer(self, key: str, default=_REQUIRED, low=None, high=None) -> int:
        value, given = self._get(key, default, "an integer")
        if given:
            _check_number(value, self._path(key), low, high, integer=True)
        return value

    def number(self, key: str, default=_REQUIRED, low=None, high=None) -> float:
        value, given = self._get(key, default, "a number")
        if given:
            _check_number(value, self._path(key), low, high, integer=False)
        return float(value)

    def strings(self, key: str, default=_REQUIRED) -> list[str]:
        value, given = self._get(key, default, "a list")
        if given and not (isinstance(value, list) and all(isinstance(v, str) for v in value)):
            raise ProtocolFileError(f"{self._path(key)}: must be a list of strings")
        return value

    def integers(self, key: str, default=_REQUIRED, low=None) -> list[int] | None:
        value, given = self._get(key, default, "a list")
        if given:
            if not isinstance(value, list):
                raise ProtocolFileError(f"{self._path(key)}: must be a list of integers")
            for i, v in enumerate(value):
                _check_number(v, f"{self._path(key)}[{i}]", low, None, integer=True)
        return value

    def table(self, key: str, default=_REQUIRED) -> _Table:
        value, _ = self._get(key, default, "a table")
        return _Table(value, self._path(key))

    def list_of_tables(self, key: str) -> list[_Table]:
        value, given = self._get(key, [], "a list of tables")
        if given and not isinstance(value, list):
            raise ProtocolFileError(f"{self._path(key)}: must be [[{key}]] tables")
        return [_Table(v, f"{self._path(key)}[{i}]") for i, v in enumerate(value)]

    def done(self) -> None:
        unknown = sorted(set(self.raw) - self.read)
        if unknown:
            where = f"{self.where}: " if self.where else ""
            raise ProtocolFileError(f"{where}unknown key(s) {', '.join(map(repr, unknown))}")


def _check_number(value, path: str, low, high, integer: bool) -> None:
    if isinstance(value, bool) or not isinstance(value, int if integer else int | float):
        raise ProtocolFileError(f"{path}: must be {'an integer' if integer else 'a number'}")
    if value != value or (low is not None and value < low) or (high is not None and value > high):
        bounds = f"at least {low}" if high is None else f"in [{low}, {high}]"
        raise ProtocolFileError(f"{path}: {value} is out of range ({bounds})")
