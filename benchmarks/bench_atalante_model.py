"""Benchmark the Atalante model's building blocks (what the 3D gait NLP and the simulator will call).

* building the model (yaml + body tree + URDF), the Pinocchio model, the CasADi functions;
* per call: Pinocchio crba / nonLinearEffects / rnea / frame Jacobian, and the CasADi (SX, not
  compiled) mass_matrix / bias / rnea / sole Jacobian / flat-sole impact functions;
* MuJoCo: one 1 ms step of the exoskeleton standing under joint PD (real-time factor), empty and
  with a human subject.

Usage: PYTHONPATH=src/hzd_core .venv/bin/python benchmarks/bench_atalante_model.py [--calls N] [--json PATH]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src" / "hzd_core"))

import pinocchio as pin  # noqa: E402
from machine import describe_machine  # noqa: E402 (benchmarks/machine.py, next to this script)

from hzd_core.atalante.model import build_model  # noqa: E402
from hzd_core.flat_foot.mujoco import FlatFootMujocoSim  # noqa: E402
from hzd_core.flat_foot.symbolic import AtalanteSymbolic  # noqa: E402
from hzd_core.human import random_subjects  # noqa: E402


def per_call_us(function, calls: int) -> float:
    """Median over 5 batches of the mean time per call (microseconds)."""
    batches = []
    for _ in range(5):
        started = time.perf_counter()
        for _ in range(calls):
            function()
        batches.append((time.perf_counter() - started) / calls * 1e6)
    return float(np.median(batches))


def timed(function):
    started = time.perf_counter()
    result = function()
    return result, time.perf_counter() - started


def bench(calls: int) -> dict:
    results = {"machine": describe_machine()}
    model, results["build_model_s"] = timed(build_model)
    pinocchio_model, results["pinocchio_model_s"] = timed(model.pinocchio_model)
    symbolic, results["casadi_functions_s"] = timed(lambda: AtalanteSymbolic(model))
    impact = symbolic.impact("left_sole")
    data = pinocchio_model.createData()
    rng = np.random.default_rng(0)
    q = model.standing_configuration() + rng.uniform(-0.2, 0.2, 18)
    dq, ddq = rng.uniform(-1, 1, 18), rng.uniform(-1, 1, 18)
    frame = pinocchio_model.getFrameId("left_sole")
    jacobian = symbolic.sole_jacobian("left_sole")

    def pinocchio_jacobian():
        pin.computeJointJacobians(pinocchio_model, data, q)
        pin.framesForwardKinematics(pinocchio_model, data, q)
        return pin.getFrameJacobian(pinocchio_model, data, frame, pin.LOCAL_WORLD_ALIGNED)

    results["per_call_us"] = {
        "pinocchio_crba": per_call_us(lambda: pin.crba(pinocchio_model, data, q), calls),
        "pinocchio_nonlinear_effects": per_call_us(lambda: pin.nonLinearEffects(pinocchio_model, data, q, dq), calls),
        "pinocchio_rnea": per_call_us(lambda: pin.rnea(pinocchio_model, data, q, dq, ddq), calls),
        "pinocchio_frame_jacobian": per_call_us(pinocchio_jacobian, calls),
        "casadi_mass_matrix": per_call_us(lambda: symbolic.mass_matrix(q), calls),
        "casadi_bias": per_call_us(lambda: symbolic.bias(q, dq), calls),
        "casadi_rnea": per_call_us(lambda: symbolic.rnea(q, dq, ddq), calls),
        "casadi_sole_jacobian": per_call_us(lambda: jacobian(q), calls),
        "casadi_flat_sole_impact": per_call_us(lambda: impact(q, dq), max(calls // 10, 10)),
    }
    results["mujoco"] = {}
    for name, subject in (("empty", None), ("subject", random_subjects(1, seed=3)[0])):
        sim = FlatFootMujocoSim(build_model(subject))
        target = sim.model.standing_configuration()[6:]
        steps = 2000
        started = time.perf_counter()
        for _ in range(steps):
            sim.step(3000.0 * (target - sim.data.qpos[6:]) - 60.0 * sim.data.qvel[6:])
        elapsed = time.perf_counter() - started
        results["mujoco"][name] = {"step_us": elapsed / steps * 1e6, "real_time_factor": steps * sim.timestep / elapsed,
                                   "standing_com_height": float(sim.center_of_mass()[2])}
    return results


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--calls", type=int, default=2000, help="calls per timing batch")
    parser.add_argument("--json", type=Path, help="also write the results here")
    arguments = parser.parse_args(argv)
    results = bench(arguments.calls)
    print(f"machine: {results['machine']}")
    print(f"build: model {results['build_model_s'] * 1e3:.1f} ms, Pinocchio {results['pinocchio_model_s'] * 1e3:.1f} "
          f"ms, CasADi functions {results['casadi_functions_s'] * 1e3:.0f} ms")
    for name, value in results["per_call_us"].items():
        print(f"  {name:30s} {value:8.1f} us")
    for name, value in results["mujoco"].items():
        print(f"  MuJoCo step ({name}): {value['step_us']:.0f} us, real-time factor {value['real_time_factor']:.1f}")
    if arguments.json is not None:
        arguments.json.write_text(json.dumps(results, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
