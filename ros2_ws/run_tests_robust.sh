#!/usr/bin/env bash
# Tests that detect machine dependence (make test-robust): the numerical tests once more under another
# OpenBLAS kernel type than run_tests.sh pins, then the system tests with every core kept busy by another
# process, as on a loaded CI runner. A test that passes by `make test` and fails here depends on the
# machine: on its BLAS kernels' rounding, or on having the CPU to itself.
# OTHER_CORETYPE: the kernel type of the first part (default Prescott: SSE3 only, runs on any x86-64).
# Arguments go to pytest in both parts (e.g. -x, -k). Both parts run; the exit status is 1 if either failed.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
NUMERICAL_TESTS="src/hzd_core/test src/hzd_planner/test"

echo "== test-robust: the numerical tests ($NUMERICAL_TESTS) with OPENBLAS_CORETYPE=${OTHER_CORETYPE:-Prescott}"
failed=0
OPENBLAS_CORETYPE="${OTHER_CORETYPE:-Prescott}" NO_LINT=1 TEST_PATHS="$NUMERICAL_TESTS" \
  bash ros2_ws/run_tests.sh "$@" || failed=1

busy=()
stop_busy() {
  for pid in "${busy[@]}"; do
    kill "$pid" 2>/dev/null || true
  done
}
trap stop_busy EXIT
for _ in $(seq "$(nproc)"); do
  ( while :; do :; done ) &
  busy+=("$!")
done
echo "== test-robust: the system tests (tests) beside ${#busy[@]} busy processes (pids ${busy[*]})"
NO_LINT=1 TEST_PATHS="tests" bash ros2_ws/run_tests.sh "$@" || failed=1
exit "$failed"
