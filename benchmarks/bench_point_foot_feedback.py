"""A point-foot biped's step-to-step feedback: plan, difference the MuJoCo step-to-step map, design gains, walk.

A 3D point-foot orbit is unstable however well the joints track it (Bolt's: eigenvalues ~2.5 a step). This
script measures what the controller's event-based update of the outputs (:mod:`hzd_core.control.step_feedback`)
does for one gait of a point-foot robot file:

1. plan the gait cold (``--weights``, ``--nodes``);
2. difference its step-to-step map in MuJoCo, through the controller every robot uses, at the section
   ``--phase`` of the step: the state there is perturbed in the zero-dynamics coordinates (the base's roll and
   pitch, the base's angular rates; its position and velocity re-solved so that the stance point stays put),
   and the joint offsets of the rest of the step in the swing leg's joints; the map's Jacobians are
   central differences of the state at the same phase of the next step (gait frame);
3. design a discrete LQR gain on them, and walk the gait ``--steps`` steps with the gain scaled by each
   ``--scales`` (0: the open loop).

Usage: .venv/bin/python benchmarks/bench_point_foot_feedback.py [--robot-file FILE] [--weights 1,1e-3]
       [--nodes 21] [--phase 0.5] [--scales 0 0.05 0.1 0.13 0.16 0.2 1] [--steps 40] [--json PATH]
(default: ODRI Bolt, src/hzd_core/hzd_core/models/published/bolt.robot.yaml)
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import mujoco
import numpy as np
import pinocchio as pin
import scipy.linalg

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src" / "hzd_core"))

from machine import describe_machine  # noqa: E402 (benchmarks/machine.py, next to this script)

from hzd_core import robots  # noqa: E402
from hzd_core.control import ControllerConfig, GaitTracker, HzdController  # noqa: E402
from hzd_core.control.step_feedback import StepFeedback  # noqa: E402
from hzd_core.flat_foot.mujoco import FlatFootMujocoSim  # noqa: E402
from hzd_core.hardware import RobotState  # noqa: E402
from hzd_core.models.robot_files import load_robot_file  # noqa: E402
from hzd_core.planning import PlanRequest, plan_gait  # noqa: E402

BOLT = ROOT / "src" / "hzd_core" / "hzd_core" / "models" / "published" / "bolt.robot.yaml"
ROTATION, RATES = (3, 4), (3, 4, 5)          # roll, pitch in q; the base's angular rates in dq
SWING_JOINTS = (3, 4, 5)                     # the gait frame's left (swing) leg, actuated order
STEP = {"angle": 0.02, "rate": 0.1, "offset": 0.05}     # rad, rad/s, rad: the differences' half-widths


class StepMap:
    """The gait walked in MuJoCo from its post-impact state; states at ``phase`` of each step, gait frame."""

    def __init__(self, gait, phase: float):
        self.gait, self.phase = gait, phase
        self.model = robots.robot(gait.robot).build_model()
        self.sim = FlatFootMujocoSim(self.model)
        self.tracker = GaitTracker.from_gait(gait)
        self.pinocchio = self.model.pinocchio_model()
        self.stance_frame = self.pinocchio.getFrameId("right_sole")
        n = self.n = self.model.nq
        self.measured = (*ROTATION, *(n + i for i in RATES))
        nodes = np.concatenate([np.asarray(gait.trajectory["q"]), np.asarray(gait.trajectory["dq"])], axis=1)
        at = phase * gait.step_duration
        self.reference = np.array([np.interp(at, gait.trajectory["t"], nodes[:, i]) for i in self.measured])
        self.start = np.concatenate([np.asarray(gait.post_impact_q), np.asarray(gait.post_impact_dq)])

    def feedback(self, gain) -> StepFeedback:
        return StepFeedback(self.measured, self.reference, gain, phase=self.phase)

    def walk(self, gain, steps: int, kick=None, offsets=None) -> list[np.ndarray]:
        """The measured states of up to ``steps`` steps after the first (fewer if it falls); ``kick`` (a state
        change) and ``offsets`` (joint offsets) are applied at the first step's section."""
        sim, n = self.sim, self.n
        sim.reset(self.start[:n], self.start[n:])
        defaults = robots.robot(self.gait.robot).evaluation_defaults(self.gait)
        config = ControllerConfig.for_tracker(self.tracker, **{**defaults, "startup_blend_time": 0.0,
                                                               "step_feedback": self.feedback(gain)})
        controller = HzdController(self.tracker, config)
        states, first = [], True
        limit = (steps + 2) * 2.0 * self.gait.step_duration
        while sim.time < limit and not sim.has_fallen():
            measured_before = controller.data.step_offset is not None
            torque = self._tick(controller)
            if not measured_before and controller.data.step_offset is not None:
                frame = self.tracker.relabel if controller.data.mirrored else np.eye(n)
                state = np.concatenate([frame @ sim.q, frame @ sim.dq])
                if controller.data.steps >= 1:
                    states.append(state[list(self.measured)])
                    if len(states) >= steps:
                        break
                elif first:
                    first = False
                    self._perturb(frame, kick, offsets, controller)
                    torque = self._tick(controller)
            sim.step(torque, steps=1)
        return states

    def _tick(self, controller) -> np.ndarray:
        sim = self.sim
        state = RobotState(q=sim.q, dq=sim.dq, contact=sim.foot_contacts(), stamp=sim.time, status=0)
        return controller.update(state, sim.time)[0]

    def _perturb(self, frame, kick, offsets, controller) -> None:
        sim, n = self.sim, self.n
        if kick is not None:
            q, dq = sim.q, sim.dq
            stance = self._stance_point(q)
            q = q + frame @ kick[:n]
            q[:3] += stance - self._stance_point(q)
            dq = dq + frame @ kick[n:]
            jacobian = pin.computeFrameJacobian(self.pinocchio, self.pinocchio.createData(), q, self.stance_frame,
                                                pin.LOCAL_WORLD_ALIGNED)[:3]
            dq[:3] = -(jacobian[:, 3:] @ dq[3:])       # the stance point does not move
            sim.data.qpos[:], sim.data.qvel[:] = q, dq     # in place: the clock and the contacts go on
            mujoco.mj_forward(sim.mjmodel, sim.data)
        if offsets is not None:
            controller.data.step_offset = offsets

    def _stance_point(self, q) -> np.ndarray:
        data = self.pinocchio.createData()
        pin.framesForwardKinematics(self.pinocchio, data, q)
        return data.oMf[self.stance_frame].translation.copy()


def jacobians(step_map: StepMap) -> tuple[np.ndarray, np.ndarray]:
    """(A, B) of the step-to-step map at the section: central differences."""
    n, m = step_map.n, len(step_map.tracker.joint_names)
    zero = np.zeros((m, len(step_map.measured)))
    a = np.zeros((len(step_map.measured), len(step_map.measured)))
    for column, index in enumerate(step_map.measured):
        width = STEP["angle"] if index < n else STEP["rate"]
        kick = np.zeros(2 * n)
        ends = []
        for sign in (1.0, -1.0):
            kick[index] = sign * width
            ends.append(step_map.walk(zero, 1, kick=kick)[0])
        a[:, column] = (ends[0] - ends[1]) / (2.0 * width)
    b = np.zeros((len(step_map.measured), len(SWING_JOINTS)))
    for column, joint in enumerate(SWING_JOINTS):
        ends = []
        for sign in (1.0, -1.0):
            offsets = np.zeros(m)
            offsets[joint] = sign * STEP["offset"]
            ends.append(step_map.walk(zero, 1, offsets=offsets)[0])
        b[:, column] = (ends[0] - ends[1]) / (2.0 * STEP["offset"])
    return a, b


def lqr_gain(a, b, m: int, weight: float = 10.0) -> np.ndarray:
    """The joint-offset gain ``-K`` (m x measured; the swing leg's rows) of the discrete LQR."""
    riccati = scipy.linalg.solve_discrete_are(a, b, np.eye(a.shape[0]), weight * np.eye(b.shape[1]))
    swing = np.linalg.solve(weight * np.eye(b.shape[1]) + b.T @ riccati @ b, b.T @ riccati @ a)
    gain = np.zeros((m, a.shape[0]))
    gain[list(SWING_JOINTS)] = -swing
    return gain


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--robot-file", type=Path, default=BOLT)
    parser.add_argument("--weights", default="1,1e-3")
    parser.add_argument("--nodes", type=int, default=21)
    parser.add_argument("--phase", type=float, default=0.5)
    parser.add_argument("--scales", type=float, nargs="+", default=[0.0, 0.05, 0.1, 0.13, 0.16, 0.2, 1.0])
    parser.add_argument("--steps", type=int, default=40)
    parser.add_argument("--json", type=Path)
    args = parser.parse_args(argv)
    w1, w2 = (float(value) for value in args.weights.split(","))
    loaded = load_robot_file(args.robot_file)
    started = time.perf_counter()
    result = plan_gait(PlanRequest(robot=loaded.robot.name, w1=w1, w2=w2, num_nodes=args.nodes))
    if not result.success:
        print(f"planning failed: {result.message}", file=sys.stderr)
        return 1
    planned = time.perf_counter() - started
    step_map = StepMap(result.gait, args.phase)
    started = time.perf_counter()
    a, b = jacobians(step_map)
    gain = lqr_gain(a, b, len(step_map.tracker.joint_names))
    designed = time.perf_counter() - started
    closed = a + b @ gain[list(SWING_JOINTS)]
    report = {"machine": describe_machine(), "robot": loaded.robot.name, "weights": [w1, w2], "nodes": args.nodes,
              "phase": args.phase, "plan_s": round(planned, 1), "design_s": round(designed, 1),
              "open_loop_eigenvalues": sorted(np.abs(np.linalg.eigvals(a)).round(3).tolist(), reverse=True),
              "lqr_eigenvalues": sorted(np.abs(np.linalg.eigvals(closed)).round(3).tolist(), reverse=True),
              "walks": []}
    for scale in args.scales:
        steps = len(step_map.walk(scale * gain, args.steps)) + 1      # the first step is not measured
        report["walks"].append({"scale": scale, "steps": steps})
        print(json.dumps({"scale": scale, "steps": steps}), flush=True)
    print(json.dumps({key: value for key, value in report.items() if key != "walks"}))
    if args.json:
        args.json.write_text(json.dumps(report, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
