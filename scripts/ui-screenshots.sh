#!/usr/bin/env bash
# The pages' screenshots in docs/img/ (ui-drive, ui-feedback, ui-guess, ui-experimenter.png),
# taken by the browser tests themselves (tests/ui/test_browser.py) in headless Chromium.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
. .venv/bin/activate
ASSIST_UI_SCREENSHOTS=docs/img python -m pytest -q tests/ui/test_browser.py "$@"
ls -l docs/img/ui-*.png
