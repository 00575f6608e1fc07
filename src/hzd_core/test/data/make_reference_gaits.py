#!/usr/bin/env python3
"""Regenerate the reference gaits of ``test_reference_gaits.py`` (one small JSON file per planned gait).

    source ros2_ws/env.sh && python src/hzd_core/test/data/make_reference_gaits.py [NAME ...]

Run it only when a gait is MEANT to change (a new formulation or bound), and say so in the commit: the
files pin what the stack plans today, so that a refactoring of the core can prove it changed nothing.
Each file holds the request, the solver status and iterations, the objective in the request's weights,
and the collocation nodes (q, dq, ddq, u), the Bezier coefficients and the step duration.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parents[1]))           # src/hzd_core, for running it without the install space

# name -> PlanRequest keywords. The Atalante robust case has 7 nodes: the same formulation as the default
# 11, at about a third of the solve time, so that the regression suite stays short.
REFERENCE_REQUESTS = {
    "amber_1_0": {"robot": "amber3m", "w1": 1.0, "w2": 0.0},
    "amber_1_1": {"robot": "amber3m", "w1": 1.0, "w2": 1.0},
    "amber_0_1": {"robot": "amber3m", "w1": 0.0, "w2": 1.0},
    "amber_1_0.3": {"robot": "amber3m", "w1": 1.0, "w2": 0.3},
    "atalante_1_0": {"robot": "atalante", "w1": 1.0, "w2": 0.0},
    "atalante_1_1e-3_7_nodes": {"robot": "atalante", "w1": 1.0, "w2": 1e-3, "num_nodes": 7},
    "rabbit_1_0": {"robot": "rabbit", "w1": 1.0, "w2": 0.0},
    "rabbit_1_1": {"robot": "rabbit", "w1": 1.0, "w2": 1.0},
}
NODE_FIELDS = ("q", "dq", "ddq", "u")


def reference_path(name: str) -> Path:
    return HERE / f"reference_gait_{name}.json"


def plan(request: dict):
    from hzd_core.planning import PlanRequest, plan_gait

    return plan_gait(PlanRequest(time_limit=600.0, **request))


def record(request: dict, result) -> dict:
    """What a reference file holds of one plan result."""
    gait = result.gait
    return {
        "request": request,
        "status": result.status,
        "iterations": result.iterations,
        "objective": result.metrics["objective"],
        "saltation_norm": result.metrics["saltation_norm"],
        "step_duration": gait.step_duration,
        "alpha": gait.alpha.tolist(),
        **{name: [list(row) for row in gait.trajectory[name].tolist()] for name in NODE_FIELDS},
    }


def main(names) -> int:
    for name in names or REFERENCE_REQUESTS:
        request = REFERENCE_REQUESTS[name]
        start = time.perf_counter()
        result = plan(request)
        if not result.success:
            print(f"{name}: {result.message}", file=sys.stderr)
            return 1
        reference_path(name).write_text(json.dumps(record(request, result), separators=(",", ":")) + "\n")
        print(f"{name}: {result.status}, {result.iterations} it, objective {result.metrics['objective']:.10g}, "
              f"{time.perf_counter() - start:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
