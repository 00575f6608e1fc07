"""Placeholder Atalante gaits in the real gait format -- NOT walking gaits.

Until the 3D gait optimisation (partial HZD, time phase, 7th-order Bezier, 12 x 8 coefficients)
produces Atalante gaits, ``standing_gait`` gives the controller something with the right shape:
a time-phase gait of degree 7 on the 12 joints whose outputs hold a symmetric standing posture
(knees slightly bent, hips slightly abducted, soles flat). Each "step" lasts ``step_duration``;
at its end the controller relabels the legs as after a footstrike (the posture is invariant under
the relabelling R, so a wrong R shows as a jump), which exercises the time phase, the stance
switching and the desired-output filter with both feet on the ground. Feed-forward torque is zero.
"""

from __future__ import annotations

import numpy as np

from hzd_core.atalante.model import MODEL_FILE, build_model
from hzd_core.flat_foot.model import FlatFootModel, standing_posture
from hzd_core.gait import Gait

DEGREE = 7          # the paper's Atalante gaits: 7th-order Bezier polynomials


def standing_gait(model: FlatFootModel | None = None, *, step_duration: float = 0.6, hip_abduction: float = 0.04,
                  nodes: int = 8) -> Gait:
    model = build_model() if model is None else model
    q = standing_posture(model, hip_abduction=hip_abduction)
    if not np.allclose(model.relabel @ q, q):     # y = roll = yaw = 0 and mirrored legs
        raise AssertionError("the standing posture must be invariant under the relabelling")
    joints = q[6:]
    alpha = np.repeat(joints[:, None], DEGREE + 1, axis=1)
    t = np.linspace(0.0, step_duration, nodes)
    n, m = model.nq, len(model.actuated)
    return Gait(
        robot="atalante", model_file=str(MODEL_FILE), coordinates=list(model.coordinates),
        actuated=list(model.actuated), relabel=np.array(model.relabel),
        contact={"stance_foot": "right_sole", "swing_foot": "left_sole", "type": "flat_foot"},
        weights={"w1": 0.0, "w2": 0.0}, bezier_degree=DEGREE, outputs=list(model.actuated), alpha=alpha,
        phase={"type": "time"}, step_duration=step_duration, post_impact_q=q, post_impact_dq=np.zeros(n),
        trajectory={"t": t, "q": np.tile(q, (nodes, 1)), "dq": np.zeros((nodes, n)), "ddq": np.zeros((nodes, n)),
                    "u": np.zeros((nodes, m))},
        metrics={"status": "synthetic: standing placeholder, not optimised"},
        targets={"kind": "standing"},
    )

