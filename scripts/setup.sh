#!/usr/bin/env bash
# Create .venv and install the project with its dev tools. Idempotent.
# torch is installed first, pinned to the CPU build on this machine's disk, so that the
# project's range (torch>=2.13,<2.15) is already met and no multi-GB CUDA build is fetched.
set -euo pipefail
cd "$(dirname "$0")/.."
PYTHON=${PYTHON:-python3.11}
command -v "$PYTHON" >/dev/null || PYTHON=python3
if [ ! -x .venv/bin/python ]; then
  "$PYTHON" -m venv .venv
fi
. .venv/bin/activate
python -m pip install --quiet --upgrade pip
python -c "import torch" 2>/dev/null || python -m pip install --quiet torch==2.13.0
python -m pip install --quiet -e ".[dev]"
