import json
import os
import subprocess
import sys

import pytest

from bench.eval import EvalBenchConfig, real_clock_replay, run
from sim.users import STRATEGIES


@pytest.mark.slow
def test_the_eval_bench_prints_the_issues_keys_from_a_store_it_made(tmp_path):
    figures = run(EvalBenchConfig(demos=4, versions=2, workers=2, max_time=15.0), str(tmp_path))
    assert figures["demos"] == 4 * len(STRATEGIES) and figures["versions"] == 2 * len(STRATEGIES)
    assert figures["eval_s"] > 0 and figures["deterministic"] is True
    assert figures["strategies"]  # versions after demos 2 and 4: v1 scores demos 3 and 4
    for row in figures["strategies"].values():
        assert 1 <= row["demos"] <= 2
        assert {"loglik_gain", "loglik_gain_ci_low"} <= set(row)
        assert set(row["accuracy"]) == {"learned", "default"}
        assert set(row["rejected"]) == {"demos", "loglik_gain"}
    export = figures["export"]
    assert export["episodes"] == 4 and export["frames"] == export["store_ticks"] > 0
    baseline = figures["baseline"]
    assert figures["speedup_batching"] == baseline["speedup_batching"] > 1
    assert figures["speedup_total"] == baseline["speedup_total"] > baseline["speedup_batching"]
    assert baseline["unbatched_log_p_max_abs_diff"] <= 2e-6  # the same evaluation, unbatched
    assert figures["real_clock_replay_max_abs"] <= 1e-9
    json.dumps(figures)


@pytest.mark.slow
def test_a_real_clock_session_replays_to_the_beliefs_it_had_live(zsession):
    """Through the services on the real clock: the assist service records each tick's
    measured dt, the store keeps it, and the replay fed those is the live belief (fed the
    demo's one dt, it is not)."""
    figures = real_clock_replay(zsession, os.environ["ASSIST_DB"], user="real-clock-test")
    assert figures["ticks"] > 100 and figures["stored_as_sent"]
    assert figures["tick_dt"]["min"] < figures["tick_dt"]["max"]  # the clock's own periods
    assert figures["max_abs"] <= 1e-9 < figures["header_dt_max_abs"]


def test_the_eval_bench_has_help():
    result = subprocess.run(
        [sys.executable, "-m", "cli", "bench", "eval", "--help"], capture_output=True, text=True
    )
    assert result.returncode == 0 and "--keep" in result.stdout
