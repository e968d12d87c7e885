"""What the service benchmarks share: percentiles, and a session's robot-side figures."""

from __future__ import annotations

import numpy as np

from protocols import keys
from protocols.messages import STATS
from services.bus import query


def percentiles(samples, *qs: float) -> list[float]:
    if len(samples) == 0:
        return [float("nan")] * len(qs)
    return [float(v) for v in np.percentile(np.asarray(samples, dtype=float), qs)]


def robot_stats(zsession, user: str, session: str) -> dict:
    """The robot's own record of one session: commands received, and for each accepted
    command the ms from the input's stamp to acceptance and to the physics step applying it."""
    return query(zsession, keys.robot_key(user, session, "stats"), b"", STATS)
