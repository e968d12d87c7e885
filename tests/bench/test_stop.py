"""Stopping under load in short form (bench/faults/stop.py): the figures' keys, and that no
service needed the SIGKILL fallback (no timing is asserted)."""

from __future__ import annotations

from bench.faults.stop import stop_cycles


def test_services_stop_under_load_without_the_sigkill_fallback():
    steps = []
    figures = stop_cycles(2, seed=1, progress=lambda done, total: steps.append((done, total)))
    assert set(figures) == {"p99_s", "sigkill_fallbacks", "cycles", "stop_s"}
    assert figures["cycles"] == 2 and len(figures["stop_s"]) == 2
    assert all(isinstance(s, float) and s > 0 for s in figures["stop_s"])
    assert figures["p99_s"] <= max(figures["stop_s"])
    assert figures["sigkill_fallbacks"] == 0
    assert steps == [(1, 2), (2, 2)]
