#!/usr/bin/env bash
# Time every command whose duration the README states, on a fresh clone of this
# repository's HEAD, and print the times as a table (the README quotes this output).
#
#   bash scripts/timings.sh            # everything: about 40 minutes on 2 cores
#   bash scripts/timings.sh --short    # without `assist demo --full` and `bench learning`
#
# Each command runs alone, one after the other, with a store of its own ($ASSIST_DB in a
# temporary folder); the clone and its .venv are removed at the end.
set -euo pipefail
here=$(cd "$(dirname "$0")/.." && pwd)
short=false
[ "${1:-}" = "--short" ] && short=true
work=$(mktemp -d /tmp/assist-timings-XXXXXX)
trap 'rm -rf "$work"' EXIT
git clone -q "$here" "$work/repo"
cd "$work/repo"
export ASSIST_DB="$work/assist.db"

echo "| command | seconds |"
echo "|---|---|"
measure() {
  local label=$1
  shift
  SECONDS=0
  if ! "$@" >"$work/out.log" 2>&1; then
    echo "timings: '$label' failed; the end of its output:" >&2
    tail -n 30 "$work/out.log" >&2
    exit 1
  fi
  echo "| \`$label\` | $SECONDS |"
}

measure "bash scripts/setup.sh (a fresh .venv)" bash scripts/setup.sh
measure "bash scripts/demo.sh (the main job, after setup)" bash scripts/demo.sh --no-progress
. .venv/bin/activate
measure "assist demo --quick" assist demo --quick --no-progress
measure "assist demo --in-process" assist demo --in-process --no-progress
measure "assist bench trajopt" assist bench trajopt --plot ''
measure "assist bench tick" assist bench tick
measure "bash scripts/test.sh (after setup)" bash scripts/test.sh
if ! $short; then
  measure "assist demo --full" assist demo --full --no-progress
  measure "assist bench learning" assist bench learning --plot ''
fi
echo
echo "measured $(date -u +%Y-%m-%d) on $(nproc) cores, $(git rev-parse --short HEAD)"
