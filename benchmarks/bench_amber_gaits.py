#!/usr/bin/env python3
"""Benchmark: the paper's three AMBER-3M gaits, (w1, w2) = (1, 0), (1, 1), (0, 1).

Prints for each gait: wall time, IPOPT iterations, ||S_e||_2 (true largest singular value),
torque cost, step length and duration; the ratio to the lab's FROST solve (~147 s for the
saltation-cost gait, shared/reference/anchors.md); and the surrogate check: the (1, 1) gait
re-solved with a sharper surrogate (Schatten p = 16 instead of 8), to show the smooth surrogate
moves the optimum by little.

    PYTHONPATH=src/hzd_core .venv/bin/python benchmarks/bench_amber_gaits.py [--repeat 3] [--no-surrogate-check]

Timings: "build" is the one-off set-up of the NLP per process (loaded from the on-disk NLP cache
when it holds it, else built; IPOPT set-up); "solve" is plan_gait's solver wall time (both
continuation stages: the first stage a problem keeps is dropped before each solve, so every run is a
whole solve), "cpu" the process CPU time of the whole plan_gait call (less sensitive to other load on
a shared machine). Medians over --repeat runs. bench_solver_speed.py times what a user waits for
(whole processes, the planner node).
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

from machine import describe_machine  # noqa: E402 (benchmarks/machine.py, next to this script)

os.environ.setdefault("OMP_NUM_THREADS", "1")        # MUMPS/BLAS threads only contend on 2 cores
ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src" / "hzd_core"))

FROST_SECONDS = 147.0
WEIGHTS = [(1.0, 0.0), (1.0, 1.0), (0.0, 1.0)]




def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--repeat", type=int, default=3, help="solves per gait (median reported)")
    parser.add_argument("--no-surrogate-check", action="store_true")
    parser.add_argument("--cold", action="store_true", help="also time a fresh `hzd-plan` process for (1, 1)")
    args = parser.parse_args()

    print(f"machine: {describe_machine()}")
    start = time.perf_counter()
    import casadi

    from hzd_core.planar.gait import gait_problem
    from hzd_core.planning import PlanRequest, plan_gait

    problem = gait_problem()
    build = time.perf_counter() - start
    print(f"casadi {casadi.__version__}; NLP: {problem.layout.size} variables, {problem.lbg.size} constraints, "
          f"{problem.num_nodes} nodes; build (imports + NLP, cache {problem.cache_status}, + IPOPT set-up) "
          f"{build:.2f} s\n")
    header = (f"{'w1':>4} {'w2':>4} {'status':>16} {'solve [s]':>10} {'cpu [s]':>9} {'iters':>6} {'||S_e||_2':>10} "
              f"{'surrogate':>10} {'torque':>8} {'step [m]':>9} {'T [s]':>7} {'v [m/s]':>8}")
    print(header)
    print("-" * len(header))
    results = {}
    for w1, w2 in WEIGHTS:
        times, cpu_times, result = [], [], None
        for _ in range(max(args.repeat, 1)):
            problem.forget_kept_stages()          # a whole continuation each time
            cpu_start = time.process_time()
            result = plan_gait(PlanRequest(w1=w1, w2=w2))
            cpu_times.append(time.process_time() - cpu_start)
            times.append(result.metrics["solve_time"])
        m = result.metrics
        results[(w1, w2)] = (statistics.median(times), result)
        print(f"{w1:4g} {w2:4g} {m['status']:>16} {statistics.median(times):10.3f} "
              f"{statistics.median(cpu_times):9.3f} {m['iterations']:6d} "
              f"{m['saltation_norm']:10.4f} {m['saltation_surrogate']:10.4f} {m['torque_cost']:8.4f} "
              f"{m['step_length']:9.4f} {m['step_duration']:7.4f} {m['mean_speed']:8.4f}"
              + ("" if result.success else f"   FAILED: {result.message}"))
    solve_11 = results[(1.0, 1.0)][0]
    stages = results[(1.0, 1.0)][1].metrics.get("stages", [])
    stage_text = ", ".join(f"{s['weights']} {s['iterations']} it {s['wall_time']:.2f} s" for s in stages)
    print(f"\n(1, 1): median solve {solve_11:.3f} s over {args.repeat} runs (stages: {stage_text}); "
          f"FROST ~{FROST_SECONDS:.0f} s -> {FROST_SECONDS / solve_11:.0f}x faster; "
          f"with this process's build: {solve_11 + build:.2f} s ({FROST_SECONDS / (solve_11 + build):.0f}x)")
    print("torque cost = int ||u||^2 dt / (T m u_ref^2), u_ref = 4 N m; ||S_e||_2 = numpy SVD of S_e at the "
          "pre-impact node (J_Delta by CasADi AD)")

    if not args.no_surrogate_check:
        sharp = gait_problem(schatten_p=16)
        reference = results[(1.0, 1.0)][1].metrics
        solution = sharp.solve(w1=1.0, w2=1.0)
        from hzd_core.planar.planning import gait_metrics

        metrics = gait_metrics(sharp, solution)
        print("\nsurrogate check, (1, 1): Schatten p = 8 (used) vs p = 16 (sharper, closer to sigma_max)")
        for label, m in (("p =  8", reference), ("p = 16", metrics)):
            gap = m["saltation_surrogate"] / m["saltation_norm"] - 1
            print(f"  {label}: sigma_max {m['saltation_norm']:.4f}, surrogate {m['saltation_surrogate']:.4f} "
                  f"(+{100 * gap:.2f} %), torque {m['torque_cost']:.4f}, step {m['step_length']:.4f} m, "
                  f"T {m['step_duration']:.4f} s, status {m['status']}")
        objective_8 = reference["torque_cost"] + reference["saltation_norm"] ** 2
        objective_16 = metrics["torque_cost"] + metrics["saltation_norm"] ** 2
        print(f"  true objective torque + sigma_max^2: p = 8 -> {objective_8:.4f}, p = 16 -> {objective_16:.4f} "
              f"({100 * (objective_8 / objective_16 - 1):+.2f} %)")

    if args.cold:
        command = [sys.executable, "-m", "hzd_planner.cli", "--w1", "1", "--w2", "1", "-q", "-o", "/tmp/bench_11.yaml"]
        env = dict(os.environ, PYTHONPATH=f"{ROOT / 'src' / 'hzd_core'}:{ROOT / 'src' / 'hzd_planner'}")
        start = time.perf_counter()
        completed = subprocess.run(command, env=env, capture_output=True, text=True)
        print(f"\ncold `hzd-plan --w1 1 --w2 1` (fresh process, imports + build + solve): "
              f"{time.perf_counter() - start:.2f} s, exit {completed.returncode}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
