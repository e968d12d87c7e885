#!/usr/bin/env bash
# Set up (if needed) and run the main job: the simulated study on the embedded default.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
. .venv/bin/activate
exec assist demo "$@"
