"""How a demo's trajectories are stored (services/store.py): compactly and exactly, each
column as little-endian float64 bytes, all of them one zlib blob, with each column's shape
in the row, so a demo read back equals the one written, bit for bit."""

from __future__ import annotations

import math
import zlib

import numpy as np

DEMO_COLUMNS = (
    "time",
    "position",
    "orientation",
    "user_twist",
    "command_twist",
    "posterior",
    "alpha",
)
# demos recorded before they were kept lack them
OPTIONAL_DEMO_COLUMNS = ("joints", "aperture", "tick_dt", "robot_twist")


def columns_of(demo: dict) -> tuple[str, ...]:
    """The columns a demo has: every required one, and the optional ones it carries."""
    return DEMO_COLUMNS + tuple(n for n in OPTIONAL_DEMO_COLUMNS if demo.get(n) is not None)


def encode_columns(demo: dict) -> tuple[dict, bytes]:
    """The demo's columns as one zlib blob of float64s, with each column's shape;
    ValueError for a column with NaN or infinite values."""
    shapes, chunks = {}, []
    for name in columns_of(demo):
        values = np.asarray(demo[name], dtype="<f8")
        if values.size and not np.all(np.isfinite(values)):
            raise ValueError(f"demo column {name!r} has NaN or infinite values")
        shapes[name] = list(values.shape)
        chunks.append(values.tobytes())
    return shapes, zlib.compress(b"".join(chunks), 1)  # level 6: 2.5x the time, 2% smaller


def decode_columns(shapes: dict, data: bytes, arrays: bool = False) -> dict:
    """The columns of a stored demo: lists (as on the wire), or with `arrays` read-only
    numpy arrays (no copy: what offline evaluation reads by the hundred)."""
    raw = zlib.decompress(data)
    out, offset = {}, 0
    for name in (*DEMO_COLUMNS, *OPTIONAL_DEMO_COLUMNS):
        if name not in shapes:  # a demo stored before the column was kept
            out[name] = None
            continue
        shape = shapes[name]
        count = math.prod(shape)
        values = np.frombuffer(raw, dtype="<f8", count=count, offset=offset).reshape(shape)
        offset += 8 * count
        out[name] = values if arrays else values.tolist()
    return out
