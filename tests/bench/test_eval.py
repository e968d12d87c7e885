import json
import subprocess
import sys

import pytest

from bench.eval import EvalBenchConfig, run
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
    export = figures["export"]
    assert export["episodes"] == 4 and export["frames"] == export["store_ticks"] > 0
    assert figures["baseline"]["speedup"] > 0
    json.dumps(figures)


def test_the_eval_bench_has_help():
    result = subprocess.run(
        [sys.executable, "-m", "cli", "bench", "eval", "--help"], capture_output=True, text=True
    )
    assert result.returncode == 0 and "--keep" in result.stdout
