"""The fast way in for a well-formed message: one msgspec decoder per schema, made from the
schema itself (protocols/schema.py), that decodes and checks a message in C.

It only ever says yes. A message it takes comes back exactly as the schema's own validator
would return it; anything it does not take (a wrong field, a value out of range, a key
given twice, a string holding a colon, a schema it cannot express) goes to that validator,
which refuses it with the code and the words it always has. So the wire contract, its error
codes and docs/protocol.md stay as they are, and the hand-written checks stay the one
definition of what is refused. What it saves: a state's decoding and checking took 40 µs
warm and 200 µs on a cold cache (docs/performance.md); this takes 2 and 50.

A JSON object whose key is given twice is refused (which value counts would depend on the
parser), but msgspec keeps the last one. Outside strings, each key of a JSON object has
exactly one colon after it, and nothing else has one: so a message is taken only when its
colons are as many as the keys it decoded to, which no repeated key (and no string with a
colon in it) allows.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TYPE_CHECKING, Annotated, Any, Literal, Optional, Union

import msgspec

if TYPE_CHECKING:
    from protocols.schema import Field, Schema

INT64 = (-(2**63), 2**63 - 1)
Decode = Callable[[bytes | str], dict | None]


class Unsupported(Exception):
    """A schema (or a part of it) that a msgspec type cannot say exactly: its messages all
    go to the hand-written validator."""


def decoder_for(schema: Schema) -> Decode | None:
    """The fast decoder of `schema`'s messages, or None where it cannot have one."""
    try:
        struct, convert = _struct(schema, top=True)
    except Unsupported:
        return None
    decoder = msgspec.json.Decoder(struct)

    def decode(payload: bytes | str) -> dict | None:
        try:
            message = decoder.decode(payload)
        except msgspec.MsgspecError:
            return None
        out, keys = convert(message)
        colon = b":" if isinstance(payload, bytes | bytearray) else ":"
        if keys < 0 or payload.count(colon) != keys:
            return None
        return out

    return decode


# a converter takes what msgspec decoded and returns (the validator's value, the JSON
# object keys it held), or (None, -1) where the hand-written validator must look closer


def _struct(schema: Schema, top: bool = False) -> tuple[type, Callable[[Any], tuple]]:
    if not schema.strict:  # an open schema keeps unknown fields, which a Struct drops
        raise Unsupported(schema.id)
    fields: list[tuple] = []
    rename: dict[str, str] = {}
    parts: list[tuple[str, Callable, Any]] = []  # (the attribute, its converter, its default)
    versioned = top and bool(schema.version)
    if versioned:
        fields.append(("f_schema", Literal[schema.id]))  # type: ignore[valid-type]
    else:  # a nested object may carry a `schema` key, which the validator drops unread
        fields.append(("f_schema", Any, msgspec.UNSET))
    rename["f_schema"] = "schema"
    for index, (name, spec) in enumerate(schema.fields.items()):
        attribute = f"f{index}"
        kind, convert = _field(spec)
        if spec.required:
            fields.append((attribute, kind))
        else:
            fields.append((attribute, Union[kind, msgspec.UnsetType], msgspec.UNSET))  # noqa: UP007
        rename[attribute] = name
        default = list(spec.default) if isinstance(spec.default, list) else spec.default
        parts.append((name, attribute, convert, default))
    # required fields first, as a Struct wants (each is named by its JSON key anyway)
    fields.sort(key=lambda f: len(f) == 3)
    struct = msgspec.defstruct(
        f"Wire_{schema.name.replace('.', '_')}_{schema.version}",
        fields,
        rename=rename,
        forbid_unknown_fields=True,
    )

    position = {attribute: i for i, attribute in enumerate(struct.__struct_fields__)}
    marker = position["f_schema"]
    steps = [
        (name, position[attribute], None if field_convert is _as_is else field_convert, default)
        for name, attribute, field_convert, default in parts
    ]
    unset, astuple = msgspec.UNSET, msgspec.structs.astuple

    def convert(message) -> tuple:
        values = astuple(message)  # one call, not one attribute lookup a field
        keys = 1 if versioned else 0
        if not versioned and values[marker] is not unset:
            keys += 1 + _keys_within(values[marker])
        out = {}
        for name, at, field_convert, default in steps:
            value = values[at]
            if value is unset:
                out[name] = list(default) if isinstance(default, list) else default
                continue
            keys += 1
            if field_convert is None:
                out[name] = value
                continue
            value, inner = field_convert(value)
            if inner < 0:
                return None, -1
            out[name], keys = value, keys + inner
        return out, keys

    return struct, convert


def _bounds(low, high) -> dict:
    meta = {}
    if low is not None:
        meta["ge"] = low
    if high is not None:
        meta["le"] = high
    return meta


def _number(low, high) -> Any:
    if isinstance(low, tuple) or isinstance(high, tuple):
        raise Unsupported("a number with bounds by component")
    meta = _bounds(low, high)
    return Annotated[float, msgspec.Meta(**meta)] if meta else float


def _field(spec: Field) -> tuple[Any, Callable[[Any], tuple]]:
    """A field's msgspec type and its converter; a converter returns (value, keys), with
    keys < 0 where the validator must decide."""
    kind = spec.kind
    plain = _as_is
    if kind == "number":
        typed = _number(spec.low, spec.high)
    elif kind == "int":
        if isinstance(spec.low, tuple) or isinstance(spec.high, tuple):
            raise Unsupported("an int with bounds by component")
        low = INT64[0] if spec.low is None else max(INT64[0], math.ceil(spec.low))
        high = INT64[1] if spec.high is None else min(INT64[1], math.floor(spec.high))
        typed = Annotated[int, msgspec.Meta(ge=low, le=high)]
    elif kind == "str":
        typed = Literal[spec.choices] if spec.choices else str  # type: ignore[valid-type]
    elif kind == "bool":
        typed = bool
    elif kind == "vector":
        typed, plain = _vector(spec)
    elif kind == "list":
        typed, plain = _list(spec)
    elif kind == "object":
        if spec.item is None or not hasattr(spec.item, "fields"):
            raise Unsupported("an object without a schema")
        typed, nested = _struct(spec.item)
        plain = nested
    elif kind == "any":
        typed, plain = Any, _any
    else:
        raise Unsupported(f"the kind {kind!r}")
    if spec.nullable:
        typed = Optional[typed]  # noqa: UP045
        inner = plain
        plain = lambda value: (None, 0) if value is None else inner(value)  # noqa: E731
    return typed, plain


def _as_is(value) -> tuple:
    return value, 0


def _vector(spec: Field) -> tuple[Any, Callable]:
    low, high = spec.low, spec.high
    if isinstance(low, tuple) or isinstance(high, tuple):
        length = spec.length
        if length is None:
            raise Unsupported("a vector of any length with bounds by component")
        lows = low if isinstance(low, tuple) else (low,) * length
        highs = high if isinstance(high, tuple) else (high,) * length
        if len(lows) < length or len(highs) < length:
            raise Unsupported("fewer bounds than components")
        items = tuple(_number(lo, hi) for lo, hi in zip(lows, highs, strict=False))[:length]
        typed = tuple[items]  # type: ignore[valid-type]
    else:
        sized = {"min_length": spec.length, "max_length": spec.length} if spec.length else {}
        typed = list[_number(low, high)]  # type: ignore[misc]
        if sized:
            typed = Annotated[typed, msgspec.Meta(**sized)]
    norm = spec.norm

    def convert(values) -> tuple:
        values = list(values)
        if norm is not None and math.sqrt(sum(v * v for v in values)) > norm:
            return None, -1
        return values, 0

    return typed, convert


def _list(spec: Field) -> tuple[Any, Callable]:
    item = spec.item
    if item is None:
        raise Unsupported("a list without its items' kind")
    if hasattr(item, "fields"):  # a Schema
        typed, convert_item = _struct(item)
    else:
        typed, convert_item = _field(item)

    def convert(values) -> tuple:
        out, keys = [], 0
        for value in values:
            value, inner = convert_item(value)
            if inner < 0:
                return None, -1
            out.append(value)
            keys += inner
        return out, keys

    return list[typed], convert  # type: ignore[valid-type]


def _any(value) -> tuple:
    return value, _keys_within(value)


def _keys_within(value) -> int:
    """The keys of every JSON object within a decoded value."""
    if isinstance(value, dict):
        return len(value) + sum(_keys_within(v) for v in value.values())
    if isinstance(value, list):
        return sum(_keys_within(v) for v in value)
    return 0
