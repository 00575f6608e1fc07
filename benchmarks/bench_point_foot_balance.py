"""A point-foot robot's gaits walked in MuJoCo with and without the controller's balance, and what a tick costs.

For each ``--weights`` x ``--nodes``, the gait is planned cold from the robot file, then walked in MuJoCo through
``evaluate_gait`` (the robot file's controller, as ``hzd-evaluate run`` walks it): ``--steps`` steps unperturbed
and after a push of each ``--pushes`` (m/s, at the fifth step), with the balance at each ``--gains`` (the
placement gain; the robot file's when not given) and without it. Then the controller's update is timed on the
first gait's orbit with and without the balance (the 1 kHz loop's budget is 1 ms).

Usage: .venv/bin/python benchmarks/bench_point_foot_balance.py [--robot-file FILE] [--weights 1,0 1,1e-4 1,1e-3]
       [--nodes 11 21] [--gains 1.0 1.2 1.4] [--steps 60] [--pushes 0.1 -0.1 0.2 -0.2] [--json PATH]
(default: ODRI Bolt, src/hzd_core/hzd_core/models/published/bolt.robot.yaml)
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src" / "hzd_core"))

from machine import describe_machine  # noqa: E402 (benchmarks/machine.py, next to this script)

from hzd_core import robots  # noqa: E402
from hzd_core.control import ControllerConfig, GaitTracker, HzdController  # noqa: E402
from hzd_core.evaluation.closed_loop import evaluate_gait  # noqa: E402
from hzd_core.hardware import RobotState  # noqa: E402
from hzd_core.models.robot_files import load_robot_file  # noqa: E402
from hzd_core.planning import PlanRequest, plan_gait  # noqa: E402

BOLT = ROOT / "src" / "hzd_core" / "hzd_core" / "models" / "published" / "bolt.robot.yaml"
TIMED_TICKS = 2000


def walks(gait, balance, steps: int, pushes) -> dict:
    """Steps walked unperturbed and after each push, with ``balance`` (None: without one)."""
    options = {"balance": balance}
    walked = {"none": evaluate_gait(gait, engine="mujoco", steps=steps, controller_options=options).steps}
    for push in pushes:
        result = evaluate_gait(gait, engine="mujoco", steps=steps, perturbation=f"push:{push:g}@5",
                               controller_options=options)
        walked[f"{push:+g}"] = result.steps
    return walked


def tick_time(gait, balance) -> float:
    """Mean wall time of one controller update (us) along the gait's planned nodes, cycled."""
    tracker = GaitTracker.from_gait(gait)
    defaults = robots.robot(gait.robot).evaluation_defaults(gait)
    controller = HzdController(tracker, ControllerConfig.for_tracker(tracker, **{**defaults, "balance": balance}))
    nodes = list(zip(gait.trajectory["t"], gait.trajectory["q"], gait.trajectory["dq"], strict=True))
    contact = np.array([True, False])
    started, now = time.perf_counter(), 0.0
    for tick in range(TIMED_TICKS):
        t, q, dq = nodes[tick % len(nodes)]
        now = (tick // len(nodes)) * gait.step_duration + float(t) * 0.999
        controller.update(RobotState(q=np.asarray(q), dq=np.asarray(dq), contact=contact, stamp=now, status=0), now)
    return (time.perf_counter() - started) / TIMED_TICKS * 1e6


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--robot-file", type=Path, default=BOLT)
    parser.add_argument("--weights", nargs="+", default=["1,0", "1,1e-4", "1,1e-3"])
    parser.add_argument("--nodes", type=int, nargs="+", default=[11, 21])
    parser.add_argument("--gains", type=float, nargs="+")
    parser.add_argument("--steps", type=int, default=60)
    parser.add_argument("--pushes", type=float, nargs="+", default=[0.1, -0.1, 0.2, -0.2])
    parser.add_argument("--json", type=Path)
    args = parser.parse_args(argv)
    loaded = load_robot_file(args.robot_file)
    name = loaded.robot.name
    report = {"machine": describe_machine(), "robot": name, "steps": args.steps, "pushes": args.pushes, "gaits": []}
    first = None
    for weights in args.weights:
        w1, w2 = (float(value) for value in weights.split(","))
        for nodes in args.nodes:
            started = time.perf_counter()
            result = plan_gait(PlanRequest(robot=name, w1=w1, w2=w2, num_nodes=nodes))
            entry = {"weights": [w1, w2], "nodes": nodes, "plan_s": round(time.perf_counter() - started, 1),
                     "planned": result.success}
            if result.success:
                gait = result.gait
                first = first or gait
                balance = robots.robot(name).evaluation_defaults(gait).get("balance")
                if balance is None:
                    print(f"{args.robot_file}: its controller has no balance (controller.balance)", file=sys.stderr)
                    return 1
                entry["saltation_norm"] = round(float(gait.metrics["saltation_norm"]), 2)
                entry["without_balance"] = walks(gait, None, args.steps, args.pushes)
                gains = args.gains or [balance.settings.placement_gain]
                entry["with_balance"] = {
                    f"{gain:g}": walks(gait, dataclasses.replace(
                        balance, settings=dataclasses.replace(balance.settings, placement_gain=gain)),
                        args.steps, args.pushes) for gain in gains}
            print(json.dumps(entry), flush=True)
            report["gaits"].append(entry)
    if first is not None:
        balance = robots.robot(name).evaluation_defaults(first)["balance"]
        report["tick_us"] = {"without_balance": round(tick_time(first, None), 1),
                             "with_balance": round(tick_time(first, balance), 1)}
        print(json.dumps({"tick_us": report["tick_us"], "machine": report["machine"]}))
    if args.json:
        args.json.write_text(json.dumps(report, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
