import re

import pytest

from protocols import keys
from protocols.messages import COMMAND, INPUT, SCENE, SESSION_START, STATE, SessionOptions
from protocols.schema import ERROR_CODES, Field, ProtocolError, Schema, dumps


def refused(schema, payload) -> str:
    with pytest.raises(ProtocolError) as info:
        schema.parse(payload)
    return info.value.code


def test_an_input_round_trips_with_defaults():
    message = INPUT.parse(INPUT.dump(linear=[0.1, 0.0, -0.05], tick=3))
    assert message["linear"] == [0.1, 0.0, -0.05]
    assert message["angular"] == [0.0, 0.0, 0.0]
    assert message["close"] is False and message["tick"] == 3 and message["sent_ns"] is None


def test_each_class_of_bad_input_has_its_code():
    good = {"schema": "assist.input/1", "linear": [0.0, 0.0, 0.0]}
    assert refused(INPUT, b"{not json") == "malformed_json"
    assert refused(INPUT, b"\xff\xfe") == "malformed_json"
    assert refused(INPUT, b"[1, 2]") == "malformed_json"
    assert refused(INPUT, dumps({**good, "schema": "assist.input/2"})) == "wrong_schema"
    assert refused(INPUT, dumps({"schema": "assist.input/1"})) == "wrong_schema"
    assert refused(INPUT, dumps({**good, "linar": [0, 0, 0]})) == "wrong_schema"
    assert refused(INPUT, dumps({**good, "linear": [0, 0]})) == "wrong_schema"
    assert refused(INPUT, dumps({**good, "linear": ["a", 0, 0]})) == "wrong_schema"
    assert refused(INPUT, dumps({**good, "close": 1})) == "wrong_schema"
    assert refused(INPUT, b'{"schema": "assist.input/1", "linear": [NaN, 0, 0]}') == "not_finite"
    assert refused(INPUT, b'{"schema": "assist.input/1", "linear": [1e999, 0, 0]}') == "not_finite"
    assert refused(INPUT, dumps({**good, "linear": [2.0, 0, 0]})) == "out_of_range"
    assert refused(INPUT, dumps({**good, "tick": -1})) == "out_of_range"


def test_booleans_are_not_numbers_and_integers_are_json_integers_of_64_bits():
    base = {"schema": "assist.command/1", "episode": 0, "twist": [0.0] * 6}
    assert refused(COMMAND, dumps({**base, "tick": True})) == "wrong_schema"
    assert refused(COMMAND, dumps({**base, "tick": 1.5})) == "wrong_schema"
    assert refused(COMMAND, dumps({**base, "tick": 2.0})) == "wrong_schema"
    assert refused(COMMAND, b'{"schema": "assist.command/1", "episode": 0, "tick": 1e308}') == (
        "wrong_schema"
    )
    assert refused(COMMAND, dumps({**base, "tick": 2**64})) == "out_of_range"
    assert COMMAND.parse(dumps({**base, "tick": 2**63 - 1}))["tick"] == 2**63 - 1
    assert refused(SESSION_START, SESSION_START.dump(seed=-(2**70))) == "out_of_range"


def test_payloads_no_parser_reads_the_same_way_are_malformed():
    good = '{"schema": "assist.input/1", "linear": [0, 0, 0]'
    assert refused(INPUT, (good + ', "linear": [0.5, 0, 0]}').encode()) == "malformed_json"
    assert refused(INPUT, b"[" * 3_000 + b"]" * 3_000) == "malformed_json"  # within 8 KiB
    # past the input's size limit, refused unread whatever it holds
    assert refused(INPUT, b"[" * 100_000 + b"]" * 100_000) == "out_of_range"
    assert refused(INPUT, b'{"schema": "assist.input/1", "tick": ' + b"9" * 5000 + b"}") == (
        "malformed_json"
    )
    huge = b'{"schema": "assist.input/1", "linear": [' + b"9" * 400 + b", 0, 0]}"
    assert refused(INPUT, huge) == "not_finite"


def test_each_part_of_a_twist_is_bounded_by_its_own_limit():
    base = {"schema": "assist.command/1", "episode": 0, "tick": 0}
    assert COMMAND.parse(dumps({**base, "twist": [0.9, 0, 0, 2.9, 0, 0]}))["twist"][3] == 2.9
    assert refused(COMMAND, dumps({**base, "twist": [1.5, 0, 0, 0, 0, 0]})) == "out_of_range"
    assert refused(COMMAND, dumps({**base, "twist": [0, 0, 0, 0, 0, 3.5]})) == "out_of_range"


def test_session_options_take_their_defaults_from_the_schema():
    defaults = SessionOptions()
    for name, spec in SESSION_START.fields.items():
        assert getattr(defaults, name) == spec.default, name
    options = SessionOptions(seed=4, difficulty="wall", policy="optimised", session="s")
    assert SessionOptions.parse(options.message()) == options
    assert b'"session"' not in SessionOptions().message()


def test_choices_and_nested_objects_are_checked():
    assert refused(SESSION_START, SESSION_START.dump(difficulty="medium")) == "out_of_range"
    scene = {
        "seed": 1,
        "difficulty": "easy",
        "obstacles": [],
        "start_position": [0, 0, 0.3],
        "start_orientation": [0, 0, 0, 1],
        "objects": [
            {
                "box": {
                    "name": "a",
                    "center": [0, 0, 0],
                    "half_extents": [-1, 0, 0],
                    "yaw": 0,
                    "color": [1, 1, 1, 1],
                },
                "grasps": [],
            }
        ],
    }
    with pytest.raises(ProtocolError, match=r"objects\[0\]\.box\.\.?half_extents"):
        SCENE.validate(scene)


def test_dump_refuses_to_send_nan():
    with pytest.raises(ValueError):
        STATE.dump(time=float("nan"))


def test_error_codes_are_a_closed_set():
    with pytest.raises(ValueError):
        ProtocolError("oops", "not a code")
    assert len(set(ERROR_CODES)) == len(ERROR_CODES)


def test_session_keys_parse_back_and_bad_names_are_refused():
    key = keys.session_key("alice", "s1", "input")
    assert key == "assist/v1/alice/s1/input"
    assert keys.parse_session_key(key) == ("alice", "s1", "input")
    assert keys.parse_robot_key(keys.robot_key("alice", "s1", "open")) == ("alice", "s1", "open")
    assert keys.parse_start_key(keys.start_key("bob")) == "bob"
    for bad in ("assist/v1/alice/s1/nope", "assist/v2/alice/s1/input", "assist/v1/@x/s1/input"):
        with pytest.raises(ProtocolError) as info:
            keys.parse_session_key(bad)
        assert info.value.code == "bad_key"
    with pytest.raises(ProtocolError):
        keys.check_name("user", "a" * 65)


def test_every_key_is_built_and_parsed_in_one_place():
    assert keys.every_session("command", "a$*") == "assist/v1/a$*/*/command"
    assert keys.parse_alive_key(keys.alive_key("goal-learner", "host-1")) == (
        "goal-learner",
        "host-1",
    )
    assert keys.sender_of("assist/v1/alice/s1/input") == ("alice", "s1")
    assert keys.sender_of("assist/v1/al ice/s1/input") == (None, None)
    assert keys.sender_of("elsewhere/alice/s1/input") == (None, None)
    assert keys.control_sender(keys.robot_key("alice", "s1", "open")) == ("alice", "s1")
    for bad in ("assist/v1/@alive/robot", "assist/v1/alive/robot/x"):
        with pytest.raises(ProtocolError):
            keys.parse_alive_key(bad)


def test_every_message_and_key_is_documented():
    """docs/protocol.md must name every schema id, field and error code (clients in other
    languages are written from that page alone)."""
    from pathlib import Path

    from protocols import messages
    from protocols.schema import Schema

    doc = (Path(__file__).resolve().parents[2] / "docs" / "protocol.md").read_text()
    for name in dir(messages):
        schema = getattr(messages, name)
        if isinstance(schema, Schema):
            if schema.version:
                assert f"`{schema.id}`" in doc, schema.id
            for field in schema.fields:
                assert f"`{field}`" in doc, f"{schema.id}.{field}"
    for code in ERROR_CODES:
        assert f"`{code}`" in doc, code
    for topic in keys.SESSION_TOPICS:
        assert f"/{topic}" in doc, topic


@pytest.mark.parametrize(
    ("vector", "said"),
    [
        ([0.5, 2.0, 0.0], "out_of_range: v[1] = 2.0 is outside [-1.0, 1.0]"),
        ([0.5, float("nan"), 0.0], "not_finite: v[1] must be finite"),
        ([1e308, 1e308, 0.0], "out_of_range: v[0] = 1e+308 is outside"),
        ([0.5, True, 0.0], "wrong_schema: v[1] must be a number"),
        ([0.5, "0", 0.0], "wrong_schema: v[1] must be a number"),
    ],
)
def test_a_vector_is_refused_naming_its_component(vector, said):
    """A vector of plain floats within bounds is taken as it is; anything else is checked
    component by component, and the error names the one that is wrong."""
    schema = Schema("t", 0, {"v": Field("vector", length=3, low=-1.0, high=1.0)})
    with pytest.raises(ProtocolError, match=re.escape(said)):
        schema.validate({"v": vector})


def test_vectors_of_floats_and_of_integers_come_back_the_same():
    bounded = Schema("t", 0, {"v": Field("vector", low=(-1.0, 0.0), high=(1.0, 2.0))})
    assert bounded.validate({"v": [0.5, 2.0]}) == bounded.validate({"v": [0.5, 2]})
    assert bounded.validate({"v": [1, 0]})["v"] == [1.0, 0.0]
    assert all(type(v) is float for v in bounded.validate({"v": [1, 0]})["v"])
    with pytest.raises(ProtocolError, match=re.escape("v[1] = 2.5 is outside [0.0, 2.0]")):
        bounded.validate({"v": [0.5, 2.5]})
