"""The latency bench's sessions against real services (timings are not asserted)."""

from __future__ import annotations

import pytest

from bench.latency import measure_session
from services.bus import zenoh_config
from services.registry import SESSION_SERVICES
from services.supervisor import Supervisor


@pytest.mark.slow
def test_the_optimised_p_session_plans_while_the_inputs_come():
    with Supervisor.on_free_ports(SESSION_SERVICES) as services:
        services.wait_ready()
        peers = zenoh_config(connect=services.client_endpoints())
        result = measure_session(peers, 400, "bench-test", "optimised")
    assert result["lost"] == 0 and result["inputs"] == 400
    assert result["plans"] > 0  # assistance engaged, and the planner thread ran
    assert 0 < result["p50_ms"] <= result["p99_ms"]
