"""The fast decoder (protocols/decoding.py) against the hand-written validator: for every
schema on the wire, random well-formed messages and random wrong ones, the parse must give
exactly what the validator gives, the same value or the same refusal."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from protocols import messages, ui
from protocols.decoding import decoder_for
from protocols.schema import Field, ProtocolError, Schema, loads

SCHEMAS = {
    name: value
    for module in (messages, ui)
    for name, value in vars(module).items()
    if isinstance(value, Schema)
}


def _number(rng, low, high, index=0) -> float:
    low = low[index] if isinstance(low, tuple) else low
    high = high[index] if isinstance(high, tuple) else high
    low = -5.0 if low is None else low
    high = low + 10.0 if high is None else high
    return float(rng.uniform(low, high))


def _value(rng, spec: Field | Schema):
    """A value `spec` takes."""
    if isinstance(spec, Schema):
        return _object(rng, spec)
    if spec.nullable and rng.random() < 0.2:
        return None
    kind = spec.kind
    if kind == "number":
        return _number(rng, spec.low, spec.high)
    if kind == "int":
        low = 0 if spec.low is None else math.ceil(spec.low)
        high = low + 1000 if spec.high is None else int(spec.high)
        return int(rng.integers(low, high + 1))
    if kind == "str":
        if spec.choices:
            return str(rng.choice(spec.choices))
        return "".join(rng.choice(list("abc-_é.xyz"), size=int(rng.integers(1, 8))))
    if kind == "bool":
        return bool(rng.random() < 0.5)
    if kind == "vector":
        length = spec.length if spec.length is not None else int(rng.integers(0, 5))
        values = [_number(rng, spec.low, spec.high, i) for i in range(length)]
        if spec.norm is not None and values:
            scale = np.linalg.norm(values)
            values = [v * min(1.0, 0.9 * spec.norm / scale) for v in values] if scale else values
        return values
    if kind == "list":
        return [_value(rng, spec.item) for _ in range(int(rng.integers(0, 3)))]
    if kind == "object":
        return _object(rng, spec.item)
    return {"a": [1, 2.5, "x"], "b": None} if rng.random() < 0.5 else int(rng.integers(9))


def _object(rng, schema: Schema) -> dict:
    out = {"schema": schema.id} if schema.version else {}
    for name, spec in schema.fields.items():
        if spec.required or rng.random() < 0.6:
            out[name] = _value(rng, spec)
    return out


WRONG_VALUES = [
    None,
    True,
    0,
    1.0,
    -1,
    "x",
    "a:b",
    [],
    [1, 2, 3],
    {},
    {"k": 1},
    1e308,
    2**64,
    -(2**63) - 1,
    10.0**300,
]
TEXT_EDITS = [
    lambda t: t.replace(":", " : ", 1),
    lambda t: t.replace('"schema"', '"schema":"x","schema"', 1),
    lambda t: t[:-1] + ',"extra":1}',
    lambda t: t.replace("0.", "NaN", 1),
    lambda t: t.replace("1", "1e400", 1),
    lambda t: t.replace("1", "1e2", 1),
    lambda t: t[: len(t) // 2],
    lambda t: t.replace('"', "'", 1),
    lambda t: "[" + t + "]",
    lambda t: t.replace(",", ",\n ", 2),
]


def _wrong(rng, message: dict) -> str:
    """`message` made wrong (or not) in one random way, as JSON text."""
    mutated = json.loads(json.dumps(message))
    names = [n for n in mutated if n != "schema"]
    roll = rng.random()
    if names and roll < 0.45:
        name = str(rng.choice(names))
        value = mutated[name]
        if isinstance(value, list) and value and rng.random() < 0.5:
            value[int(rng.integers(len(value)))] = WRONG_VALUES[
                int(rng.integers(len(WRONG_VALUES)))
            ]
        elif isinstance(value, dict) and value and rng.random() < 0.5:
            inner = str(rng.choice(list(value)))
            value[inner] = WRONG_VALUES[int(rng.integers(len(WRONG_VALUES)))]
        else:
            mutated[name] = WRONG_VALUES[int(rng.integers(len(WRONG_VALUES)))]
    elif names and roll < 0.55:
        del mutated[str(rng.choice(names))]
    elif roll < 0.6:
        mutated["schema"] = "assist.other/1"
    text = json.dumps(mutated, separators=(",", ":"))
    if rng.random() < 0.4:
        text = TEXT_EDITS[int(rng.integers(len(TEXT_EDITS)))](text)
    return text


def _judged(schema: Schema, payload: bytes):
    """What the hand-written validator makes of `payload` (its value, or its refusal)."""
    try:
        return schema.validate(loads(payload))
    except ProtocolError as error:
        return (error.code, error.message)


def _parsed(schema: Schema, payload: bytes):
    try:
        return schema.parse(payload)
    except ProtocolError as error:
        return (error.code, error.message)


@pytest.mark.parametrize("name", sorted(SCHEMAS))
def test_the_parse_is_the_validators_judgement(name):
    schema = SCHEMAS[name]
    rng = np.random.default_rng(sum(map(ord, name)))
    for _ in range(150):
        message = _object(rng, schema)
        well_formed = json.dumps(message, separators=(",", ":")).encode()
        assert _parsed(schema, well_formed) == _judged(schema, well_formed)
        wrong = _wrong(rng, message).encode()
        assert _parsed(schema, wrong) == _judged(schema, wrong), wrong


def test_the_hot_messages_have_a_fast_decoder():
    for schema in (messages.INPUT, messages.STATE, messages.COMMAND, messages.BELIEF):
        decode = decoder_for(schema)
        assert decode is not None
        message = _object(np.random.default_rng(0), schema)
        assert decode(json.dumps(message).encode()) == schema.validate(message)


def test_a_repeated_key_is_left_to_the_validator():
    payload = b'{"schema":"assist.input/1","linear":[0,0,0],"linear":[0.5,0,0],"sent_ns":1,"seq":0}'
    assert decoder_for(messages.INPUT)(payload) is None
    with pytest.raises(ProtocolError) as refused:
        messages.INPUT.parse(payload)
    assert refused.value.code == "malformed_json"


def test_an_open_schema_has_none():
    assert decoder_for(Schema("open", 1, {"a": Field("int")}, strict=False)) is None
