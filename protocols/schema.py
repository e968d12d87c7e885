"""A small declarative validator for JSON messages, so every service checks every message the
same way and a sender learns exactly which field was wrong.

A message is a JSON object with a `schema` field naming its type and version
("assist.input/1"). Numbers must be finite: JSON's NaN/Infinity extensions are refused.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from typing import Any

from protocols.decoding import decoder_for

ERROR_CODES = (
    "malformed_json",  # the payload is not UTF-8 JSON, or not an object
    "wrong_schema",  # the schema id, a missing or unknown field, or a field's type is wrong
    "not_finite",  # a number is NaN or infinite
    "out_of_range",  # a value lies outside its declared range (or the robot's limits)
    "unknown_session",  # no live session has this user and session id
    "unknown_user",  # nothing is stored for this user
    "bad_key",  # the key expression does not fit the key space
    "unavailable",  # a service the request needs is not alive
    "episode_over",  # input after the episode ended; start another episode first
    "out_of_order",  # a simulated-clock command for a tick the robot is not at
    "unknown_query",  # a guess for a snippet not shown, or answered already
    "over_quota",  # a documented limit (sessions per user or in all) is reached: end one first
    "internal",  # the service failed; the message was dropped and nothing stored changed
)


class ProtocolError(ValueError):
    """A message refused, with a machine-readable code and a message for people."""

    def __init__(self, code: str, message: str):
        if code not in ERROR_CODES:
            raise ValueError(f"unknown error code {code!r}")
        super().__init__(f"{code}: {message}")
        self.code = code
        self.message = message


@dataclass(frozen=True)
class Field:
    """One field: `kind` is number, int, str, bool, vector, list, object or any.

    vector: `length` numbers (or any length when None); list: items checked by `item`;
    object: a nested `Schema` (without a schema id). `low`/`high` bound numbers and each
    vector component (a tuple: each component by its own bound); `choices` restricts
    strings; `norm` bounds a vector's Euclidean norm. Every int is a JSON integer (no
    fraction, no exponent) within 64 bits.
    """

    kind: str
    required: bool = True
    default: Any = None
    length: int | None = None
    low: float | tuple[float, ...] | None = None
    high: float | tuple[float, ...] | None = None
    norm: float | None = None
    choices: tuple[str, ...] = ()
    item: Field | Schema | None = None
    nullable: bool = False


_UNMADE = object()  # a schema whose fast decoder is not made yet

# a schema id -> the most bytes a message of it may have (protocols/messages.py sets them for
# what clients send the services: a 1 MB string is refused unread, not parsed)
MAX_BYTES: dict[str, int] = {}


@dataclass(frozen=True)
class Schema:
    """`strict`: unknown fields are refused (a sender's typo should not pass silently);
    open schemas (stats replies, whose counters grow) keep them."""

    name: str
    version: int
    fields: dict[str, Field] = field(default_factory=dict)
    strict: bool = True

    @property
    def id(self) -> str:
        return f"{self.name}/{self.version}" if self.version else self.name

    def parse(self, payload: bytes | str) -> dict:
        """Decode and validate; raises ProtocolError. Vectors come back as lists of floats.
        A payload past the schema's size limit (MAX_BYTES) is refused before it is decoded.
        A well-formed one is taken by the schema's fast decoder (protocols/decoding.py);
        anything else is judged by `validate`, which says what is wrong."""
        limit = MAX_BYTES.get(self.id)
        if limit is not None and len(payload) > limit:
            raise ProtocolError(
                "out_of_range", f"{self.id}: {len(payload)} bytes, more than its {limit}"
            )
        fast = self.__dict__.get("_fast", _UNMADE)
        if fast is _UNMADE:  # made at first use (a frozen dataclass: set past its guard)
            fast = decoder_for(self)
            object.__setattr__(self, "_fast", fast)
        if fast is not None:
            message = fast(payload)
            if message is not None:
                return message
        return self.validate(loads(payload))

    def validate(self, message: Any) -> dict:
        if not isinstance(message, dict):
            raise ProtocolError("malformed_json", f"{self.id}: expected a JSON object")
        if self.version:
            got = message.get("schema")
            if got != self.id:
                raise ProtocolError("wrong_schema", f"expected schema {self.id!r}, got {got!r}")
        return _check_object(self, message, "")

    def dump(self, **values: Any) -> bytes:
        """Encode a message of this schema (the sender's values are trusted, not checked)."""
        return dumps({"schema": self.id, **values}) if self.version else dumps(values)


def _refuse_constant(name: str) -> float:
    raise ProtocolError("not_finite", f"{name} is not a JSON number; numbers must be finite")


def _unique_keys(pairs: list[tuple[str, Any]]) -> dict:
    """An object whose keys are all different: with a repeated key, which value counts
    would depend on the parser, so the message is refused."""
    out = dict(pairs)
    if len(out) != len(pairs):
        seen: set[str] = set()
        repeated = next(k for k, _ in pairs if k in seen or seen.add(k))
        raise ProtocolError("malformed_json", f"the key {repeated!r} appears more than once")
    return out


def loads(payload: bytes | str) -> Any:
    try:
        text = payload.decode("utf-8") if isinstance(payload, bytes | bytearray) else payload
        return json.loads(text, parse_constant=_refuse_constant, object_pairs_hook=_unique_keys)
    except ProtocolError:
        raise
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ProtocolError("malformed_json", str(exc)) from None
    except RecursionError:
        raise ProtocolError("malformed_json", "the payload is nested too deeply") from None
    except ValueError as exc:  # an integer of more digits than Python converts
        raise ProtocolError("malformed_json", str(exc)) from None


def dumps(message: Any) -> bytes:
    return json.dumps(message, separators=(",", ":"), allow_nan=False).encode()


def _check_object(schema: Schema, message: dict, where: str) -> dict:
    unknown = set(message) - set(schema.fields) - {"schema"}
    if unknown and schema.strict:
        raise ProtocolError("wrong_schema", f"{schema.id}: unknown field(s) {sorted(unknown)}")
    out = {name: message[name] for name in unknown}
    for name, spec in schema.fields.items():
        path = f"{where}{name}"
        if name not in message:
            if spec.required:
                raise ProtocolError("wrong_schema", f"{schema.id}: missing field {path!r}")
            out[name] = list(spec.default) if isinstance(spec.default, list) else spec.default
            continue
        out[name] = _check(spec, message[name], path)
    return out


INT64 = (-(2**63), 2**63 - 1)


def _number(value: Any, path: str, integer: bool = False) -> float | int:
    if integer:
        if isinstance(value, bool) or not isinstance(value, int):
            shown = f"{value!r:.40}"
            raise ProtocolError("wrong_schema", f"{path} must be an integer, got {shown}")
        if not INT64[0] <= value <= INT64[1]:
            raise ProtocolError("out_of_range", f"{path} is outside the 64-bit integer range")
        return value
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ProtocolError("wrong_schema", f"{path} must be a number, got {value!r:.40}")
    try:
        number = float(value)
    except OverflowError:  # an integer too large for a double
        number = math.inf
    if not math.isfinite(number):
        raise ProtocolError("not_finite", f"{path} must be finite, got {value!r:.40}")
    return value


def _bound(bound: float | tuple[float, ...] | None, index: int | None) -> float | None:
    return bound[index or 0] if isinstance(bound, tuple) else bound


def _bounded(spec: Field, value: float, path: str, index: int | None = None) -> None:
    low, high = _bound(spec.low, index), _bound(spec.high, index)
    if (low is not None and value < low) or (high is not None and value > high):
        raise ProtocolError("out_of_range", f"{path} = {value!r} is outside [{low}, {high}]")


def _plain_floats(spec: Field, values: list) -> list[float] | None:
    """A vector's components as they are, when all are finite floats within their bounds
    (what every well-formed vector decodes to); None where any needs a closer look. The
    per-component checks below say which one is wrong, and name it with its path: making
    those names was most of a state's validation, so a vector that passes skips them."""
    if not all(type(v) is float for v in values):
        return None
    if not math.isfinite(sum(values)):  # a NaN or an infinity, or only an overflow
        return None
    low, high = spec.low, spec.high
    if isinstance(low, tuple) or isinstance(high, tuple):
        lows = low if isinstance(low, tuple) else (low,) * len(values)
        highs = high if isinstance(high, tuple) else (high,) * len(values)
        if len(lows) < len(values) or len(highs) < len(values):
            return None
        inside = all(
            (lo is None or v >= lo) and (hi is None or v <= hi)
            for v, lo, hi in zip(values, lows, highs, strict=False)
        )
        return list(values) if inside else None
    if values and low is not None and min(values) < low:
        return None
    if values and high is not None and max(values) > high:
        return None
    return list(values)


def _check(spec: Field, value: Any, path: str) -> Any:
    if value is None and spec.nullable:
        return None
    kind = spec.kind
    if kind in ("number", "int"):
        number = _number(value, path, integer=kind == "int")
        _bounded(spec, number, path)
        return float(number) if kind == "number" else number
    if kind == "str":
        if not isinstance(value, str):
            raise ProtocolError("wrong_schema", f"{path} must be a string, got {value!r}")
        if spec.choices and value not in spec.choices:
            raise ProtocolError("out_of_range", f"{path} = {value!r}; choose from {spec.choices}")
        return value
    if kind == "bool":
        if not isinstance(value, bool):
            raise ProtocolError("wrong_schema", f"{path} must be true or false, got {value!r}")
        return value
    if kind == "vector":
        if not isinstance(value, list) or (spec.length is not None and len(value) != spec.length):
            size = f"{spec.length} numbers" if spec.length is not None else "numbers"
            raise ProtocolError("wrong_schema", f"{path} must be a list of {size}, got {value!r}")
        numbers = _plain_floats(spec, value)
        if numbers is None:  # something to refuse, or ints: each component, by its path
            numbers = [float(_number(v, f"{path}[{i}]")) for i, v in enumerate(value)]
            for i, v in enumerate(numbers):
                _bounded(spec, v, f"{path}[{i}]", i)
        if spec.norm is not None and math.sqrt(sum(v * v for v in numbers)) > spec.norm:
            raise ProtocolError("out_of_range", f"{path} has norm above {spec.norm}: {numbers}")
        return numbers
    if kind == "list":
        if not isinstance(value, list):
            raise ProtocolError("wrong_schema", f"{path} must be a list, got {value!r}")
        item = spec.item
        if isinstance(item, Schema):
            return [_nested(item, v, f"{path}[{i}]") for i, v in enumerate(value)]
        return [_check(item, v, f"{path}[{i}]") for i, v in enumerate(value)]
    if kind == "object":
        return _nested(spec.item, value, path)
    if kind == "any":
        return value
    raise ValueError(f"unknown field kind {kind!r}")


def _nested(schema: Schema, value: Any, path: str) -> dict:
    if not isinstance(value, dict):
        raise ProtocolError("wrong_schema", f"{path} must be an object, got {value!r}")
    return _check_object(schema, value, f"{path}.")
