"""`assist bench load` in a short form: one point of 8 sessions, each service's CPU per
input beside the in-process cost of the same tick."""

import pytest

from bench import load


@pytest.mark.slow
def test_eight_sessions_give_each_services_cpu_per_input_and_the_in_process_cost():
    figures = load.run(seconds=1.0, step=8, max_sessions=8)
    (point,) = figures["curve"]
    # what is lost, and the p99, depend on how busy the host is: counted, not judged here
    assert point["sessions"] == 8 and point["inputs"] > 0
    per_input = figures["cpu_ms_per_input"]
    assert per_input.keys() == {"robot", "assist"} and all(v > 0 for v in per_input.values())
    assert figures["cpu_ms_per_input_in_process"] > 0
    assert figures["cpu_ratio_to_in_process"] == pytest.approx(
        sum(per_input.values()) / figures["cpu_ms_per_input_in_process"]
    )


@pytest.mark.slow
def test_through_a_router_a_killed_assist_services_sessions_are_taken_over():
    figures = load.handover(2, seed=0, verbose=False, routed=True)
    # every session of the killed one is commanded again (how soon is the machine's)
    assert figures["handover_sessions"] > 0
    assert figures["handover_resumed"] == figures["handover_sessions"]
    assert figures["handover_s"] is not None
