"""The exoskeleton's gait planned cold with each way of holding the outputs, and walked in MuJoCo.

For each way (``dynamics``, ``position``, ``exact``; :data:`hzd_core.plan_result.OUTPUT_CONSTRAINTS`), wearer and
weighting: the cold solve's iterations and wall time, the objective and ``||S_e||_2``, how far the Bezier outputs
are from the node trajectory (positions and velocities), the stance sole's drift over the step, and the steps
walked in MuJoCo (of ``--steps``) at the evaluation's controller settings.

Usage: .venv/bin/python benchmarks/bench_exoskeleton_outputs.py [--modes dynamics exact] [--subject H M]
       [--weights 1,1e-3 1e-6,1e6] [--nodes 11] [--steps 20] [--json PATH]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src" / "hzd_core"))

from machine import describe_machine  # noqa: E402 (benchmarks/machine.py, next to this script)

from hzd_core.atalante.model import build_model  # noqa: E402
from hzd_core.evaluation.closed_loop import evaluate_gait  # noqa: E402
from hzd_core.flat_foot import gait as nlp  # noqa: E402
from hzd_core.gait_consistency import NodeOutputs  # noqa: E402
from hzd_core.human import HumanSubject  # noqa: E402
from hzd_core.plan_result import OUTPUT_CONSTRAINTS  # noqa: E402


def weights(text: str) -> tuple[float, float]:
    w1, w2 = (float(value) for value in text.split(","))
    return w1, w2


def measure(mode: str, subject, w1: float, w2: float, nodes: int, steps: int) -> dict:
    problem = nlp.FlatFootGaitProblem(build_model(subject), num_intervals=(nodes - 1) // 2, output_constraint=mode)
    solution = problem.solve(w1=w1, w2=w2, time_limit=900.0)
    metrics = nlp.flat_foot_gait_metrics(problem, solution)
    gait = nlp.solution_to_gait(problem, solution, weights={"w1": w1, "w2": w2}, metrics=metrics)
    outputs = NodeOutputs(gait)
    walk = evaluate_gait(gait, steps=steps, engine="mujoco")
    return {"mode": mode, "subject": None if subject is None else [subject.height, subject.mass],
            "weights": [w1, w2], "nodes": nodes, "status": solution.status, "iterations": solution.iterations,
            "solve_s": round(solution.wall_time, 1), "failures": nlp.solution_failures(problem, solution),
            "objective": solution.objective, "saltation_norm": metrics["saltation_norm"],
            "output_error_rad": float(np.abs(outputs.y).max()),
            "output_velocity_error": float(np.abs(outputs.dy).max()),
            "stance_sole_drift_m": metrics["stance_sole_drift"], "steps_walked": walk.steps, "walked": walk.walked}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--modes", nargs="+", choices=OUTPUT_CONSTRAINTS, default=["dynamics", "exact"])
    parser.add_argument("--subject", type=float, nargs=2, metavar=("HEIGHT", "MASS"), help="default: empty")
    parser.add_argument("--weights", type=weights, nargs="+", default=[(1.0, 1e-3), (1e-6, 1e6)])
    parser.add_argument("--nodes", type=int, default=nlp.DEFAULT_INTERVALS * 2 + 1)
    parser.add_argument("--steps", type=int, default=20)
    parser.add_argument("--json", type=Path)
    args = parser.parse_args(argv)
    subject = None if args.subject is None else HumanSubject(height=args.subject[0], mass=args.subject[1])
    print(describe_machine(), flush=True)
    rows = []
    for mode in args.modes:
        for w1, w2 in args.weights:
            rows.append(measure(mode, subject, w1, w2, args.nodes, args.steps))
            print(json.dumps(rows[-1]), flush=True)
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
