"""The hybrid model of AMBER walking: one stance domain, the swing-foot guard, the reset map.

* Stance domain: ``D ddq + H = B u + J_st^T lambda`` with the point-foot holonomic constraint
  ``J_st ddq + dJ_st dq = 0`` (the right foot is the stance foot, pinned at the origin).
* Guard: ``h(x) = p_sw^z(q)`` (swing-foot height), crossed with ``dp_sw^z < 0``.
* Reset (paper eq. 5): plastic impact of the swing foot,
  ``[D, -J^T; J, 0] [dq+; dF] = [D dq-; 0]``, then the relabelling ``R`` (swap legs).
  CHOICE: the reset also shifts the horizontal coordinate, ``x+ = x- - p_sw^x(q-)``, so every
  step starts with the new stance foot at the origin and the whole state (x included) is
  periodic. Effect on ``S_e``: the x row of ``J_Delta`` is ``-d(p_sw^x - x)/dq`` instead of
  ``e_x^T``, i.e. a horizontal perturbation of the pre-impact state is removed by the reset
  (translation invariance) instead of passed through with gain one.

The impact, guard and reset map are built once per model (:func:`impact_event`, from the
robot-agnostic pieces of :mod:`hzd_core.impact`); ``J_Delta`` is the exact Jacobian of the reset map
by automatic differentiation.
"""

from __future__ import annotations

from functools import lru_cache

import casadi as ca
import numpy as np

from hzd_core.impact import Guard, ImpactEvent, PlasticImpact, ResetMap
from hzd_core.planar.model import PlanarBipedModel
from hzd_core.saltation import SaltationTerms


@lru_cache(maxsize=4)
def swing_foot_impact(model: PlanarBipedModel) -> PlasticImpact:
    """The plastic impact of the swing foot (point contact, 2 impulse components), before relabelling."""
    return PlasticImpact(model.mass_matrix, model.swing_jacobian, name="impact")


def reset_configuration(model: PlanarBipedModel, q):
    """q+ = R q- with the horizontal shift that puts the new stance foot at the origin."""
    shift = ca.SX.zeros(model.n)
    shift[0] = model.swing_foot(q)[0]
    return ca.DM(model.relabel) @ q - shift


@lru_cache(maxsize=4)
def impact_event(model: PlanarBipedModel) -> ImpactEvent:
    """The guard (swing-foot height), the reset map (impact, relabelling, x-shift) and the impact of AMBER."""
    n = model.n
    x = ca.SX.sym("x", 2 * n)
    q, dq = x[:n], x[n:]
    impact = swing_foot_impact(model)
    dq_plus, _ = impact.post_impact(q, dq)
    x_plus = ca.vertcat(reset_configuration(model, q), ca.DM(model.relabel) @ dq_plus)
    return ImpactEvent(guard=Guard.from_expression(x, model.swing_foot(q)[1]),
                       reset=ResetMap.from_expression(x, x_plus), impact=impact)


def reset_map(model: PlanarBipedModel, x_minus) -> np.ndarray:
    return impact_event(model).reset.apply(x_minus)


def amber_saltation(model, x_minus, *, closed_loop=None, F_minus=None, F_plus=None) -> SaltationTerms:
    """Saltation terms of the AMBER hybrid model at the pre-impact state ``x_minus``.

    ``F_minus``/``F_plus`` default to ``closed_loop(x_minus)`` and ``closed_loop(Delta(x_minus))``
    (``closed_loop`` is a vector field ``x -> dx``, e.g. :class:`hzd_core.hybrid.ClosedLoopField`);
    on an optimised orbit pass the trajectory's own derivatives at its last and first node.
    """
    event = impact_event(model)
    x_minus = np.asarray(x_minus, dtype=float)
    if F_minus is None or F_plus is None:
        if closed_loop is None:
            raise ValueError("give either closed_loop or both F_minus and F_plus")
        F_minus = closed_loop(x_minus) if F_minus is None else F_minus
        F_plus = closed_loop(event.reset.apply(x_minus)) if F_plus is None else F_plus
    return event.saltation(x_minus, F_minus, F_plus)


# ---------------------------------------------------------------------- outputs
def output_derivatives(model: PlanarBipedModel, alpha, theta_plus, theta_minus, q, dq, ddq=None):
    """Virtual-constraint outputs ``y = q_a - b(tau(q))`` and their time derivatives.

    Phase ``tau = (c.q - theta_plus) / (theta_minus - theta_plus)`` with ``c`` the linearised
    hip-position coefficients. Returns ``(y, dy, ddy)`` (``ddy`` None when ``ddq`` is None) and
    ``(J_y, drift_y)`` with ``ddy = J_y ddq + drift_y``. Works on SX/MX expressions.
    """
    from hzd_core.bezier import bezier_derivatives

    c = ca.DM(model.phase_coefficients)
    span = theta_minus - theta_plus
    tau = (ca.dot(c, q) - theta_plus) / span
    tau_rate = ca.dot(c, dq) / span
    b, db, ddb = bezier_derivatives(alpha, tau, order=2)
    selector = ca.DM(model.B.T)
    y = selector @ q - b
    dy = selector @ dq - db * tau_rate
    jacobian_y = selector - db @ c.T / span
    drift_y = -ddb * tau_rate**2
    ddy = None if ddq is None else jacobian_y @ ddq + drift_y
    return (y, dy, ddy), (jacobian_y, drift_y)


@lru_cache(maxsize=8)
def _closed_loop_function(model: PlanarBipedModel, degree: int, kp: float, kd: float) -> ca.Function:
    n, m = model.n, model.m
    x = ca.SX.sym("x", 2 * n)
    alpha = ca.SX.sym("alpha", m, degree + 1)
    theta = ca.SX.sym("theta", 2)
    q, dq = x[:n], x[n:]
    (y, dy, _), (jacobian_y, drift_y) = output_derivatives(model, alpha, theta[0], theta[1], q, dq)
    mass_matrix, bias = model.mass_matrix(q), model.bias(q, dq)
    jacobian, drift = model.stance_jacobian(q), model.stance_drift(q, dq)
    # Unknowns (ddq, u, lambda): dynamics, stance acceleration, ddy = -kp y - kd dy.
    system = ca.vertcat(
        ca.horzcat(mass_matrix, -ca.DM(model.B), -jacobian.T),
        ca.horzcat(jacobian, ca.SX.zeros(2, m + 2)),
        ca.horzcat(jacobian_y, ca.SX.zeros(m, m + 2)),
    )
    rhs = ca.vertcat(-bias, -drift, -kp * y - kd * dy - drift_y)
    return ca.Function("closed_loop_system", [x, alpha, theta], [system, rhs, y, dy])


class ClosedLoopField:
    """Stance-domain closed loop under input-output linearisation of the Bezier outputs.

    ``u`` makes ``ddy = -kp y - kd dy`` exactly while the stance foot stays pinned, so on the
    zero-dynamics surface the vector field equals the gait's own ``(dq, ddq)``. Call it as
    ``field(x) -> dx``; ``field.solve(x) -> (ddq, u, lambda)``.
    """

    def __init__(self, model: PlanarBipedModel, alpha, theta_range, *, kp: float, kd: float):
        self.model = model
        self.alpha = np.asarray(alpha, dtype=float)
        self.theta_range = np.asarray(theta_range, dtype=float)
        self._system = _closed_loop_function(model, self.alpha.shape[1] - 1, float(kp), float(kd))

    def solve(self, x):
        system, rhs, _, _ = self._system(x, self.alpha, self.theta_range)
        solution = np.linalg.solve(np.array(system), np.array(rhs).ravel())
        n, m = self.model.n, self.model.m
        return solution[:n], solution[n:n + m], solution[n + m:]

    def __call__(self, x) -> np.ndarray:
        ddq, _, _ = self.solve(x)
        return np.concatenate([np.asarray(x, dtype=float)[self.model.n:], ddq])

    def outputs(self, x):
        _, _, y, dy = self._system(x, self.alpha, self.theta_range)
        return np.array(y).ravel(), np.array(dy).ravel()
