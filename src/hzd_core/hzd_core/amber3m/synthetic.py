"""A synthetic AMBER-3M gait for tests, benchmarks and dry runs -- NOT a dynamically feasible gait.

Its Bezier outputs interpolate a plausible step at the scale of the lab's published gait
(step 0.665 s, linearised hip position -0.244 m -> +0.186 m): the stance hip sweeps linearly, the
stance knee stays at 0.2 rad, the swing knee flexes to about 0.9 rad mid-swing. It is periodic
through the relabelling (y_d(0) = R_a y_d(1)) and its phase is exactly the state-linear phase of the
nodes, but it was not optimised and does not satisfy the robot's dynamics. Until the planner's gaits
exist it lets the controller be exercised with the real file format and conventions.
"""

from __future__ import annotations

import numpy as np
import yaml

from hzd_core.bezier import bezier, bezier_derivatives
from hzd_core.gait import Gait
from hzd_core.models import MODEL_FILES

AMBER_MODEL = MODEL_FILES["amber3m"]

PITCH = 0.05          # constant torso lean, rad
STANCE_KNEE = 0.2     # rad
P_HIP_RANGE = (-0.244, 0.186)
STEP_DURATION = 0.665


def amber_relabel() -> np.ndarray:
    """Swap the legs of q = (x, z, pitch, q_hipR, q_kneeR, q_hipL, q_kneeL)."""
    relabel = np.eye(7)
    relabel[3:5, 3:5], relabel[5:7, 5:7] = 0.0, 0.0
    relabel[3:5, 5:7] = np.eye(2)
    relabel[5:7, 3:5] = np.eye(2)
    return relabel


def amber_phase_coefficients(model: dict) -> np.ndarray:
    """c with c.q = linearised hip position over the stance (right) foot:
    L_thigh (pitch + q_hipR) + L_shin (pitch + q_hipR + q_kneeR)."""
    thigh, shin = model["thigh"]["length"], model["shin"]["length"]
    return np.array([0.0, 0.0, thigh + shin, thigh + shin, shin, 0.0, 0.0])


def make_synthetic_amber_gait(*, step_duration: float = STEP_DURATION, nodes: int = 15) -> Gait:
    with open(AMBER_MODEL) as handle:
        model = yaml.safe_load(handle)
    coefficients = amber_phase_coefficients(model)
    leg = coefficients[2]
    shin = coefficients[4]
    theta_plus, theta_minus = P_HIP_RANGE
    hip_start = (theta_plus - shin * STANCE_KNEE) / leg - PITCH     # stance hip at tau = 0
    hip_end = (theta_minus - shin * STANCE_KNEE) / leg - PITCH      # ... and at tau = 1

    alpha = np.array([
        np.linspace(hip_start, hip_end, 6),                         # q_hipR, stance: linear in tau
        np.full(6, STANCE_KNEE),                                    # q_kneeR, stance
        np.linspace(hip_end, hip_start, 6),                         # q_hipL, swing: comes forward
        [STANCE_KNEE, 0.5, 1.2, 0.9, 0.3, STANCE_KNEE],             # q_kneeL, swing: lifts and extends
    ])
    tau = np.linspace(0.0, 1.0, nodes)
    t = tau * step_duration
    joints = np.array([bezier(alpha, value) for value in tau])
    joint_rates = np.array([bezier_derivatives(alpha, value, 1)[1] for value in tau]) / step_duration
    hip_x = np.linspace(theta_plus, theta_minus, nodes)             # hip over the stance foot (linearised)
    hip_rate = np.full(nodes, (theta_minus - theta_plus) / step_duration)
    q = np.column_stack([hip_x, np.full(nodes, 0.84), np.full(nodes, PITCH), joints])
    dq = np.column_stack([hip_rate, np.zeros(nodes), np.zeros(nodes), joint_rates])
    ddq = np.gradient(dq, t, axis=0)
    # a plausible torque shape: stance hip holds the torso, stance knee the body weight, swing small
    u = np.column_stack([
        -8.0 + 6.0 * tau, 25.0 - 10.0 * np.sin(np.pi * tau), 2.0 * np.sin(2 * np.pi * tau), -1.5 * np.ones(nodes),
    ])
    return Gait(
        robot="amber3m",
        model_file=str(AMBER_MODEL),
        coordinates=list(model["coordinates"]),
        actuated=list(model["actuated"]),
        relabel=amber_relabel(),
        contact={"stance_foot": "right_foot", "swing_foot": "left_foot", "type": "point"},
        weights={"w1": 0.0, "w2": 0.0},
        bezier_degree=5,
        outputs=list(model["actuated"]),
        alpha=alpha,
        phase={"type": "state_linear", "coefficients": coefficients.tolist(), "range": [theta_plus, theta_minus]},
        step_duration=step_duration,
        post_impact_q=q[0],
        post_impact_dq=dq[0],
        trajectory={"t": t, "q": q, "dq": dq, "ddq": ddq, "u": u},
        metrics={"synthetic": True},
        targets={"note": "synthetic test gait, not dynamically feasible"},
    )


def synthetic_state(gait: Gait, tau: float, *, left_stance: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """q, dq of the synthetic gait at phase tau, moving at the nominal speed.

    With ``left_stance`` the same posture mirrored (the robot's left leg is the stance leg).
    """
    theta_plus, theta_minus = P_HIP_RANGE
    position, slope = bezier_derivatives(gait.alpha, tau, 1)[:2]
    rate = 1.0 / gait.step_duration
    q = np.concatenate([[theta_plus + tau * (theta_minus - theta_plus), 0.84, PITCH], position])
    dq = np.concatenate([[(theta_minus - theta_plus) * rate, 0.0, 0.0], slope * rate])
    if left_stance:
        q, dq = gait.relabel @ q, gait.relabel @ dq
    return q, dq
