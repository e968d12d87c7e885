#!/usr/bin/env bash
# Create .venv and install the project with its dev tools. Idempotent and quiet: the project
# is (re)installed only when pyproject.toml changed since the last install, and pip's output
# goes to .venv/install.log (shown only if the install fails).
#
# torch is installed first, as its CPU build, so that the project's range (torch>=2.13,<2.15)
# is already met and nothing larger is fetched: from this machine's own wheels where it has
# them (pip's find-links), else from PyTorch's CPU index (PyPI's Linux wheel is the multi-GB
# CUDA build).
set -euo pipefail
cd "$(dirname "$0")/.."
PYTHON=${PYTHON:-python3.11}
command -v "$PYTHON" >/dev/null || PYTHON=python3
if [ ! -x .venv/bin/python ]; then
  "$PYTHON" -m venv .venv
fi
. .venv/bin/activate
LOG=.venv/install.log
quietly() {
  if ! "$@" >>"$LOG" 2>&1; then
    echo "setup: '$*' failed; its output:" >&2
    cat "$LOG" >&2
    exit 1
  fi
}
: >"$LOG"
if ! python -c "import torch" 2>/dev/null; then
  quietly python -m pip install --upgrade pip
  if ! python -m pip install --no-index --no-deps torch==2.13.0 >>"$LOG" 2>&1; then
    quietly python -m pip install --no-deps torch==2.13.0 \
      --index-url https://download.pytorch.org/whl/cpu
  fi
fi
STAMP=.venv/.installed-pyproject
if [ ! -f "$STAMP" ] || ! cmp -s pyproject.toml "$STAMP"; then
  quietly python -m pip install -e ".[dev]"
  cp pyproject.toml "$STAMP"
fi
# the browser pages' scripts (three.js and its URDF loader, pinned by ui/package-lock.json),
# from the npm registry: `assist ui` serves them from here, never from a CDN
UI_STAMP=ui/node_modules/.installed-lock
if command -v npm >/dev/null; then
  if [ ! -f "$UI_STAMP" ] || ! cmp -s ui/package-lock.json "$UI_STAMP"; then
    quietly npm ci --prefix ui --no-audit --no-fund
    cp ui/package-lock.json "$UI_STAMP"
  fi
else
  echo "setup: npm not found: assist ui cannot serve its pages (install node and npm)" >&2
fi
# Debian's headless Chromium, which the browser tests drive with Playwright (as root only)
if ! command -v chromium >/dev/null && [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
  apt-get install -y -q chromium >>"$LOG" 2>&1 \
    || { apt-get update -q >>"$LOG" 2>&1 && apt-get install -y -q chromium >>"$LOG" 2>&1; } \
    || echo "setup: chromium could not be installed: the browser tests will be skipped" >&2
fi
