#!/usr/bin/env bash
# `make bench`: rerun the benchmarks behind the README's numbers (about 10 minutes on 2 cores).
# Each prints the machine and load it ran on; run on an otherwise idle machine for clean figures.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
# shellcheck disable=SC1091
source ros2_ws/env.sh
export OMP_NUM_THREADS=1
run() { echo; echo "== bench: $*"; python "$@"; }
run benchmarks/bench_amber_gaits.py --repeat 3
run benchmarks/bench_solver_speed.py --repeat 3
run benchmarks/bench_planner_flood.py --repeat 3
run benchmarks/bench_amber_library.py --random 30
run benchmarks/bench_controller.py --seconds 10 --drain
run benchmarks/bench_amber_sim.py --duration 5
run benchmarks/bench_stack.py --steps 20
run benchmarks/bench_recorder.py --duration 20
run benchmarks/bench_atalante_model.py
run benchmarks/bench_atalante_loop.py --seconds 10
run benchmarks/bench_evaluation.py
