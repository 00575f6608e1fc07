"""Plan a flat-foot robot file's gaits cold, check them on the original URDF, walk them in MuJoCo.

For each weighting and node count: the cold solve's wall time and iterations, ``||S_e||_2``, the torque cost,
the outputs' distance from the node trajectory (``metrics.output_error``), the stance sole's drift, Pinocchio's
figures on the original URDF (:func:`hzd_core.flat_foot.robot_file.verify_gait`), and the steps walked
in MuJoCo (of ``--steps``) at the robot file's controller settings.

Usage: .venv/bin/python benchmarks/bench_flat_foot_gaits.py [--robot-file FILE] [--weights 1,0 1,1e-2]
       [--nodes 11 21] [--output-constraint dynamics|position] [--steps 20] [--json PATH]
(default: TALOS's legs, src/hzd_core/hzd_core/models/published/talos_legs.robot.yaml)
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src" / "hzd_core"))

from machine import describe_machine  # noqa: E402 (benchmarks/machine.py, next to this script)

from hzd_core.evaluation.closed_loop import evaluate_gait  # noqa: E402
from hzd_core.flat_foot.robot_file import verify_gait  # noqa: E402
from hzd_core.models.robot_files import load_robot_file  # noqa: E402
from hzd_core.plan_result import OUTPUT_CONSTRAINTS  # noqa: E402
from hzd_core.planning import PlanRequest, plan_gait  # noqa: E402

TALOS = ROOT / "src" / "hzd_core" / "hzd_core" / "models" / "published" / "talos_legs.robot.yaml"
FIGURES = ("dynamics_residual", "stance_velocity", "stance_drift", "periodicity", "saltation_difference")


def weights(text: str) -> tuple[float, float]:
    w1, w2 = (float(value) for value in text.split(","))
    return w1, w2


def with_output_constraint(path: Path, output_constraint: str, folder: Path) -> Path:
    """A copy of the robot file in ``folder`` with its NLP's outputs held the given way (its URDF by absolute path)."""
    data = yaml.safe_load(path.read_text())
    data["urdf"] = str((path.parent / data["urdf"]).resolve())
    data.setdefault("optimization_bounds", {})["output_constraint"] = output_constraint
    copy = folder / path.name
    copy.write_text(yaml.safe_dump(data, sort_keys=False))
    return copy


def one_gait(robot_file, name: str, w1: float, w2: float, nodes: int, steps: int) -> dict:
    started = time.perf_counter()
    result = plan_gait(PlanRequest(robot=name, w1=w1, w2=w2, num_nodes=nodes))
    row = {"w1": w1, "w2": w2, "nodes": nodes, "success": result.success, "message": result.message,
           "wall_s": round(time.perf_counter() - started, 1), "iterations": result.iterations}
    if not result.success:
        return row
    metrics = result.gait.metrics
    row.update(saltation_norm=metrics["saltation_norm"], torque_cost=metrics["torque_cost"],
               output_error=metrics["output_error"], stance_sole_drift=metrics["stance_sole_drift"])
    checked = verify_gait(robot_file, result.gait)
    row["urdf_check"] = {figure: checked[figure] for figure in FIGURES}
    walk = evaluate_gait(result.gait, steps=steps)
    row.update(steps_walked=walk.steps if not walk.walked else steps, failure=walk.failure)
    return row


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--robot-file", type=Path, default=TALOS)
    parser.add_argument("--weights", type=weights, nargs="+", default=[(1.0, 0.0), (1.0, 1e-2)])
    parser.add_argument("--nodes", type=int, nargs="+", default=[11, 21])
    parser.add_argument("--output-constraint", choices=OUTPUT_CONSTRAINTS,
                        help="override the robot file's optimization_bounds.output_constraint")
    parser.add_argument("--steps", type=int, default=20)
    parser.add_argument("--json", type=Path)
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory() as folder:
        robot_file = args.robot_file
        if args.output_constraint:
            robot_file = with_output_constraint(args.robot_file, args.output_constraint, Path(folder))
        loaded = load_robot_file(robot_file, directory=folder)
        rows = []
        for nodes in args.nodes:
            for w1, w2 in args.weights:
                row = one_gait(loaded.source, loaded.robot.name, w1, w2, nodes, args.steps)
                print(json.dumps(row), flush=True)
                rows.append(row)
    report = {"machine": describe_machine(), "robot_file": str(args.robot_file),
              "output_constraint": args.output_constraint, "gaits": rows}
    if args.json:
        args.json.write_text(json.dumps(report, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
