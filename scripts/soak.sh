#!/usr/bin/env bash
# The test suite under a second process that opens connections meanwhile: N runs of
# scripts/test.sh on a fresh clone of HEAD, with `assist demo --quick` looping in another
# fresh clone beside them (issue 23's check). Prints one line per run and per demo.
#
#   bash scripts/soak.sh        # 5 runs, about 10-12 minutes each on 2 cores
#   bash scripts/soak.sh 2      # 2 runs
set -euo pipefail
here=$(cd "$(dirname "$0")/.." && pwd)
runs=${1:-5}
work=$(mktemp -d /tmp/assist-soak-XXXXXX)
git clone -q "$here" "$work/tests" && git clone -q "$here" "$work/demo"
(cd "$work/demo" && bash scripts/setup.sh >"$work/demo-setup.log" 2>&1)
stop="$work/stop"
(
  cd "$work/demo" && . .venv/bin/activate
  n=0
  while [ ! -e "$stop" ]; do
    n=$((n + 1)) SECONDS=0
    rc=0
    assist demo --quick --no-progress --out "$work/demo/out" >"$work/demo-$n.log" 2>&1 || rc=$?
    echo "demo $n: exit $rc, ${SECONDS}s"
  done
) &
demo=$!
trap 'touch "$stop"; wait "$demo" || true' EXIT
echo "soak: $(git -C "$work/tests" log --oneline -1 | cut -c1-60); logs in $work"
failed=0
cd "$work/tests"
for i in $(seq "$runs"); do
  SECONDS=0
  rc=0
  bash scripts/test.sh >"$work/test-$i.log" 2>&1 || rc=$?
  [ "$rc" = 0 ] || failed=$((failed + 1))
  echo "test run $i: exit $rc, ${SECONDS}s, $(tail -n 1 "$work/test-$i.log")"
done
echo "soak: $((runs - failed)) of $runs green"
[ "$failed" = 0 ]
