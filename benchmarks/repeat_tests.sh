#!/usr/bin/env bash
# Run a pytest selection RUNS times in a row (each a fresh pytest process) and print one line per run:
# pass/FAIL, wall time, the load average when it started, pytest's last line. Logs in $OUT (default
# /tmp/repeat_tests). How the "20 of 20 fresh runs" figures in the README were made, e.g.
#
#   RUNS=20 bash benchmarks/repeat_tests.sh tests/test_walk_end_to_end.py -k real_processes
#
# Run it in a clone of its own (git clone; ln -s <main>/.venv .venv; make setup) to keep edits out.
set -uo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
source ros2_ws/env.sh
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST ROS_DOMAIN_ID="${ROS_DOMAIN_ID:-$(( 100 + RANDOM % 50 ))}"
RUNS="${RUNS:-20}" OUT="${OUT:-/tmp/repeat_tests}"
mkdir -p "$OUT"
passed=0
for run in $(seq 1 "$RUNS"); do
  load=$(cut -d' ' -f1 /proc/loadavg)
  started=$(date +%s)
  if timeout 900 python -m pytest -q -p no:cacheprovider "$@" > "$OUT/run_$run.log" 2>&1; then
    result=pass; passed=$((passed + 1))
  else
    result=FAIL
  fi
  echo "run $run $result $(( $(date +%s) - started )) s, load $load: $(tail -1 "$OUT/run_$run.log")"
done
echo "$passed of $RUNS runs passed (logs in $OUT)"
[ "$passed" -eq "$RUNS" ]
