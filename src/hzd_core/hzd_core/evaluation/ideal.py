"""The ideal controller the planner assumes: input-output linearisation of the Bezier outputs.

:class:`hzd_core.hybrid.ClosedLoopField` gives the torque that makes ``ddy = -kp y - kd dy`` exactly
with the stance foot pinned (the planner's output gains, kp = 100, kd = 20). On the gait's orbit this
closed loop IS the planned motion, and ``S_e`` is the saltation matrix of exactly this hybrid system,
so it is the setting in which the paper's claim is a statement about the model. It needs the exact
model's stance information, so it runs with the hybrid engine only; the torque is computed once per
tick and held (1 kHz, like the node), with no torque limit unless one is given.

It answers ``update(state, now) -> (torque, info)`` like :class:`hzd_core.control.HzdController`, so
:func:`hzd_core.evaluation.evaluate_gait` drives both the same way.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hzd_core.control import Mode


@dataclass
class _IdealData:
    mirrored: bool = False
    steps: int = 0
    last_impact_phase: float = float("nan")


@dataclass
class _IdealInfo:
    mode: Mode
    reason: str
    impact: bool
    tau: float


class IdealController:
    """Computed-torque (IO-linearising) tracking of a state-phase planar-biped gait (AMBER-3M, RABBIT) on the
    gait's robot's model; see the module docstring."""

    def __init__(self, gait, *, torque_limit: float | None = None, gains: tuple[float, float] | None = None):
        from hzd_core.hybrid import ClosedLoopField
        from hzd_core.planar.model import planar_model

        if gait.phase.get("type") != "state_linear":
            raise ValueError("the ideal controller needs a state-phase (HZD) gait")
        model = planar_model(gait.robot)
        output_gains = (gait.metrics or {}).get("output_gains") or {}
        kp, kd = gains or (output_gains.get("kp", 100.0), output_gains.get("kd", 20.0))
        self.field = ClosedLoopField(model, gait.alpha, gait.phase["range"], kp=float(kp), kd=float(kd))
        self.relabel = np.asarray(model.relabel)
        self.relabel_joints = self.relabel[np.ix_(model.actuated_index, model.actuated_index)]
        self.coefficients = np.asarray(model.phase_coefficients)
        self.theta_plus, theta_minus = (float(v) for v in gait.phase["range"])
        self.theta_span = theta_minus - self.theta_plus
        self.torque_limit = torque_limit
        self.data = _IdealData()

    def update(self, state, now):
        mirrored = bool(state.contact[1]) and not bool(state.contact[0])
        data = self.data
        impact = mirrored != data.mirrored
        q, dq = state.q, state.dq
        if mirrored:
            q, dq = self.relabel @ q, self.relabel @ dq
        if impact:
            data.steps += 1
        data.mirrored = mirrored
        tau = (float(self.coefficients @ q) - self.theta_plus) / self.theta_span
        _, torque, _ = self.field.solve(np.concatenate([q, dq]))
        if not np.all(np.isfinite(torque)):
            return np.zeros_like(torque), _IdealInfo(Mode.DAMPING, "non-finite computed torque", impact, tau)
        if self.torque_limit is not None:
            torque = np.clip(torque, -self.torque_limit, self.torque_limit)
        if mirrored:
            torque = self.relabel_joints.T @ torque
        return torque, _IdealInfo(Mode.WALKING, "", impact, tau)
