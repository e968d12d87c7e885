#!/usr/bin/env bash
# Set up (if needed) and run every test, the slow end-to-end ones included, plus lint.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
. .venv/bin/activate
ruff check .
ruff format --check .
python -m pytest -q "$@"
