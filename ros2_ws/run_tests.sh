#!/usr/bin/env bash
# Run every test: lint, each package's unit tests, then the system tests across processes.
# Each run gets its own ROS domain, and DDS discovery stays on this machine.
# TEST_PATHS: other test folders than every package's and the system tests; NO_LINT=1: no ruff (both for
# run_tests_robust.sh, which runs tests again under other conditions: the lint does not depend on them).
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
export ROS_DOMAIN_ID="${ROS_DOMAIN_ID:-$(( 60 + $$ % 40 ))}"
# shellcheck disable=SC1091
source ros2_ws/env.sh
export ROS_PYTHON_CHECK_FIELDS=1
# shellcheck disable=SC2206 # the folders are globs
paths=(${TEST_PATHS:-src/*/test tests})
echo "== test: ROS_DOMAIN_ID=$ROS_DOMAIN_ID ROS_AUTOMATIC_DISCOVERY_RANGE=$ROS_AUTOMATIC_DISCOVERY_RANGE" \
  "OPENBLAS_CORETYPE=${OPENBLAS_CORETYPE:-unset: the CPU picks}"
if [[ "${NO_LINT:-0}" != 1 ]]; then
  echo "== test: ruff"
  ruff check src tests benchmarks ros2_ws
fi
echo "== test: pytest ${paths[*]}"
python -m pytest -p no:cacheprovider "$@" "${paths[@]}"
