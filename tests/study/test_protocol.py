from pathlib import Path

import pytest

from study.protocol import MAX_TRIALS, ProtocolFileError, load, parse

EXAMPLES = sorted((Path(__file__).resolve().parents[2] / "examples").glob("*.toml"))


def minimal(**changes) -> dict:
    raw = {
        "name": "s1",
        "title": "a study",
        "consent": "You agree.",
        "factors": {"mode": {"levels": ["timid", "aggressive"]}},
        "phase": [{"name": "main", "seeds": [1, 2]}],
    }
    raw.update(changes)
    return raw


def test_every_example_protocol_loads():
    assert {p.stem for p in EXAMPLES} == {"fig2", "training", "legibility", "hindsight"}
    for path in EXAMPLES:
        protocol = load(path)
        assert protocol.name == path.stem and protocol.consent.strip()


def test_a_minimal_protocol_takes_the_defaults():
    protocol = parse(minimal())
    (phase,) = protocol.phases
    assert protocol.factors["mode"].assignment == "within"
    assert (phase.task, phase.order, phase.practice) == ("teleop", "latin", 0)
    assert phase.timeout_s == 40.0
    assert phase.factors == ("mode",) and phase.target == "told" and phase.levels == {}
    assert protocol.defaults["difficulty"] == "easy" and protocol.wrong.until == 0.6


@pytest.mark.parametrize(
    "changes, says",
    [
        ({"name": "Has Spaces"}, "name 'Has Spaces'"),
        ({"title": ""}, "title: must be a non-empty string"),
        ({"consent": 3}, "consent: must be a non-empty string"),
        ({"factors": {"speed": {"levels": ["a", "b"]}}}, "factors.speed: unknown factor"),
        ({"factors": {"mode": {"levels": ["timid"]}}}, "two levels or more"),
        ({"factors": {"mode": {"levels": ["timid", "bold"]}}}, "unknown arbitration 'bold'"),
        ({"factors": {"difficulty": {"levels": ["easy", "steep"]}}}, "'steep' is not a level"),
        (
            {"factors": {"mode": {"levels": ["timid", "aggressive"], "assignment": "across"}}},
            "assignment: 'across'; choose from within, between",
        ),
        ({"factors": {"mode": {"levels": ["timid", "timid"]}}}, "listed twice"),
        ({"factors": {}}, "at least one factor"),
        ({"defaults": {"mode": "timid"}}, "defaults.mode: a factor of the study has no default"),
        ({"defaults": {"policy": "fast"}}, "'fast' is not a level of policy"),
        ({"phase": []}, "no [[phase]]"),
        ({"phase": [{"name": "main"}]}, "phase 'main': seeds: missing"),
        ({"phase": [{"name": "main", "seeds": [1, -2]}]}, "seeds[1]: -2 is out of range"),
        ({"phase": [{"name": "main", "seeds": [1.5]}]}, "seeds[0]: must be an integer"),
        ({"phase": [{"name": "main", "seeds": []}]}, "at least one scene seed"),
        ({"phase": [{"name": "main", "seeds": [1], "sedes": [2]}]}, "unknown key(s) 'sedes'"),
        ({"phase": [{"name": "main", "seeds": [1], "order": "random"}]}, "order: 'random'"),
        ({"phase": [{"name": "main", "seeds": [1], "timeout_s": 0}]}, "timeout_s: 0 is out"),
        ({"phase": [{"name": "main", "seeds": [1], "targets": [0, 1]}]}, "one per seed (1)"),
        ({"phase": [{"name": "main", "seeds": [1], "blocks_by": ["policy"]}]}, "does not vary"),
        ({"phase": [{"name": "main", "seeds": [1], "factors": ["feedback"]}]}, "not a factor"),
        ({"phase": [{"name": "main", "seeds": [1], "questionnaire": ["sus"]}]}, "unknown 'sus'"),
        ({"phase": [{"name": "main", "seeds": [1], "set": {"mode": "timid"}}]}, "varies in"),
        ({"phase": [{"name": "main", "seeds": [1], "factors": []}]}, "mode varies in no phase"),
        (
            {"phase": [{"name": "a", "seeds": [1]}, {"name": "a", "seeds": [2]}]},
            "phase names must differ",
        ),
        ({"phase": [{"name": "main", "seeds": list(range(MAX_TRIALS))}]}, "more than 500"),
        ({"wrong": {"until": 2.0}}, "wrong.until: 2.0 is out of range"),
        (
            {"phase": [{"name": "g", "task": "guess", "seeds": [1], "target": "told"}]},
            "a guess or probe phase asks for the goal: withheld",
        ),
        ({"phase": [{"name": "main", "seeds": [1], "queries": 5}]}, "only a guess phase"),
        (
            {"factors": {"motion": {"levels": ["predictable", "legible"]}}},
            "motion varies only in a probe phase",
        ),
        (
            {"phase": [{"name": "g", "task": "guess", "seeds": [1], "queries": 0}]},
            "queries: 0 is out of range",
        ),
        ({"extra": 1}, "unknown key(s) 'extra'"),
    ],
)
def test_a_protocol_that_cannot_run_is_refused_saying_where_and_why(changes, says):
    with pytest.raises(ProtocolFileError) as info:
        parse(minimal(**changes))
    assert says in str(info.value)


def test_a_file_that_is_no_toml_or_missing_names_the_file(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "x"\nfactors = [\n')
    with pytest.raises(ProtocolFileError, match=r"bad.toml: not TOML"):
        load(bad)
    with pytest.raises(ProtocolFileError, match=r"nothing.toml: cannot be read"):
        load(tmp_path / "nothing.toml")
    bad.write_text('name = "x"\n')
    with pytest.raises(ProtocolFileError, match=r"bad.toml: title: missing"):
        load(bad)


def test_guess_and_probe_phases_withhold_the_goal():
    raw = minimal(
        factors={"motion": {"levels": ["predictable", "legible"]}},
        phase=[
            {"name": "learn", "task": "guess", "factors": [], "seeds": [1], "queries": 4},
            {"name": "test", "task": "probe", "seeds": [2, 3]},
        ],
    )
    learn, test = parse(raw).phases
    assert (learn.target, learn.queries) == ("withheld", 4)
    assert test.target == "withheld" and test.factors == ("motion",)
