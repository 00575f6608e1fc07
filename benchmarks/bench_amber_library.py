#!/usr/bin/env python3
"""Benchmark: AMBER gaits from the shipped gait library against the continuation, weighting by weighting.

For each weighting (a fixed list around the switch between low-torque and low-saltation gaits, w2/w1 ~ 0.36,
and ``--random N`` log-uniform ones in ``--range``, drawn with ``--seed``) the same request is planned twice in
this process: from the library (the default) and by the continuation (``HZD_AMBER_LIBRARY=off``; its first
stage, the torque-only gait, is solved once and kept, as in a warm planner). Printed per weighting: iterations,
solve time and objective of both, and their relative difference; then a summary: how many reached the same
optimum (within ``--tolerance``), how many a lower one from the library, how many a higher one.

    source ros2_ws/env.sh && python benchmarks/bench_amber_library.py [--random 30] [--seed 1] [--json PATH]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import sys
import tempfile
from pathlib import Path

import numpy as np
from machine import describe_machine  # noqa: E402 (benchmarks/machine.py, next to this script)

AROUND_THE_SWITCH = [(1.0, 0.3), (1.0, 0.33), (1.0, 0.345), (1.0, 0.36), (1.0, 0.365), (1.0, 0.38), (3.0, 1.0)]
LIBRARY_VARIABLE = "HZD_AMBER_LIBRARY"


def plan(w1: float, w2: float, library: bool) -> dict:
    from hzd_core.planning import PlanRequest, plan_gait

    previous = os.environ.pop(LIBRARY_VARIABLE, None)
    if not library:
        os.environ[LIBRARY_VARIABLE] = "off"
    try:
        result = plan_gait(PlanRequest(robot="amber3m", w1=w1, w2=w2))
    finally:
        os.environ.pop(LIBRARY_VARIABLE, None)
        if previous is not None:
            os.environ[LIBRARY_VARIABLE] = previous
    metrics = result.metrics
    stages = metrics.get("stages") or []
    # the continuation's kept first stage is not this request's work (a warm planner has solved it already)
    reused = sum(stage["iterations"] for stage in stages if stage.get("reused"))
    return {"success": result.success, "objective": metrics.get("objective"), "solve_time": metrics.get("solve_time"),
            "iterations": (result.iterations or 0) - reused, "initial_point": metrics.get("initial_point")}


def weightings(count: int, low: float, high: float, seed: int) -> list[tuple[float, float]]:
    rng = np.random.default_rng(seed)
    ratios = np.exp(rng.uniform(math.log(low), math.log(high), count))
    drawn = [(1.0, float(r)) if r <= 1 else (float(1 / r), 1.0) for r in np.round(ratios, 5)]
    return AROUND_THE_SWITCH + drawn


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--random", type=int, default=30, help="log-uniform weightings besides the fixed ones")
    parser.add_argument("--range", type=float, nargs=2, default=(0.003, 300.0), metavar=("LOW", "HIGH"),
                        help="of w2 / w1 (default 0.003 300)")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--tolerance", type=float, default=1e-6, help="relative objective difference: the same optimum")
    parser.add_argument("--json", type=Path, default=Path(tempfile.gettempdir()) / "bench_amber_library.json")
    args = parser.parse_args()
    print(f"machine: {describe_machine()}", flush=True)
    from hzd_core.planning import warm_up

    print(warm_up("amber3m"), flush=True)
    rows = []
    print(f"{'w1':>9} {'w2':>9} | {'library it':>10} {'s':>6} {'objective':>16} | {'contin. it':>10} {'s':>6} "
          f"{'objective':>16} | {'relative':>9}")
    for w1, w2 in weightings(args.random, *args.range, args.seed):
        ours, theirs = plan(w1, w2, True), plan(w1, w2, False)
        relative = ((ours["objective"] - theirs["objective"]) / abs(theirs["objective"])
                    if ours["success"] and theirs["success"] else float("nan"))
        rows.append({"w1": w1, "w2": w2, "library": ours, "continuation": theirs, "relative": relative})
        print(f"{w1:9.4g} {w2:9.4g} | {ours['iterations']:10d} {ours['solve_time']:6.3f} {ours['objective']:16.10g} | "
              f"{theirs['iterations']:10d} {theirs['solve_time']:6.3f} {theirs['objective']:16.10g} | {relative:9.1e}",
              flush=True)
    same = [row for row in rows if abs(row["relative"]) <= args.tolerance]
    lower = [row for row in rows if row["relative"] < -args.tolerance]
    higher = [row for row in rows if row["relative"] > args.tolerance]
    failed = [row for row in rows if not (row["library"]["success"] and row["continuation"]["success"])]
    times = [row["library"]["solve_time"] for row in rows]
    their_times = [row["continuation"]["solve_time"] for row in rows]
    print(f"\n{len(rows)} weightings: the same optimum {len(same)}, lower from the library {len(lower)} "
          f"{[(r['w1'], r['w2']) for r in lower]}, higher {len(higher)} {[(r['w1'], r['w2']) for r in higher]}, "
          f"failed {len(failed)}")
    print(f"solve time from the library: median {statistics.median(times):.3f} s, max {max(times):.3f} s; "
          f"continuation's second stage: median {statistics.median(their_times):.3f} s, max {max(their_times):.3f} s")
    print(f"machine after: {describe_machine()}")
    args.json.write_text(json.dumps(rows, indent=1))
    print(f"results: {args.json}")
    return 0 if not (higher or failed) else 1


if __name__ == "__main__":
    sys.exit(main())
