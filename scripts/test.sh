#!/usr/bin/env bash
# Set up (if needed) and run every test, the slow end-to-end ones included, plus lint.
# The tests run in worker processes (one per core, at most 4; ASSIST_TEST_WORKERS sets
# it, 0 runs them in this process), each test module whole in one worker so that its
# module fixtures are made once; pytest prints the 15 slowest at the end.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
. .venv/bin/activate
ruff check .
ruff format --check .
cores=$(nproc)
workers=${ASSIST_TEST_WORKERS:-$((cores < 4 ? cores : 4))}
python -m pytest -q -n "$workers" --dist loadscope "$@"
