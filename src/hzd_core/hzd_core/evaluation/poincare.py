"""The Poincare return map of one step, its Jacobian at the fixed point, its spectral radius.

The map is that of the system the paper's ``S_e`` describes: the exact hybrid model of AMBER-3M
(pinned stance foot, guard = swing-foot height on flat ground, reset map of paper eq. 5 with the leg
relabelling) under the planner's ideal closed loop (input-output linearisation of the Bezier
outputs, ``ddy = -kp y - kd dy``, :class:`hzd_core.hybrid.ClosedLoopField`), in continuous time:
classical RK4 with a fixed 1 ms step from the impact on, the guard located exactly inside the last
step (Illinois regula falsi on the step length). With no sampling clock the map is smooth, so finite
differences are meaningful. (The node's 1 kHz PD controller makes a sampled-data system whose
section state also depends on where the impact falls between two ticks -- it jitters by ~5e-3 from
step to step on flat ground -- so its local contraction is measured from simulation instead: the
push-recovery ``convergence_factor`` of :func:`hzd_core.evaluation.evaluate_gait`.)

Section: just after the impact. Coordinates ``z = (pitch, q_hipR, q_kneeR, q_hipL, q_kneeL,`` and
their rates``)`` in the gait's frame; ``(x, z)`` of the hip follow from the stance foot at the origin
on the ground and ``(dx, dz)`` from ``J_st dq = 0``. The fixed point starts at the gait's post-impact
state and is refined by Newton steps on ``P(z) - z``; the Jacobian is by central differences; the
spectral radius ``rho`` is its largest eigenvalue modulus (< 1: locally exponentially stable, and the
smaller, the faster a perturbation dies out).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import casadi as ca
import numpy as np

from hzd_core.gait import Gait
from hzd_core.robots import DEFAULT_ROBOT

REDUCED = np.array([2, 3, 4, 5, 6])        # pitch and the four joints in q
DEFAULT_EPSILON = 1e-6
STEP = 1e-3                                # s, RK4 step
GUARD_ARMING_HEIGHT = 1e-3                 # m, the swing foot must rise this much before the guard counts
EVENT_TOLERANCE = 1e-13


class StepFailed(RuntimeError):
    """The closed loop did not reach the guard (fell, or the step took too long)."""


@dataclass
class PoincareResult:
    spectral_radius: float
    eigenvalues: np.ndarray
    jacobian: np.ndarray
    fixed_point: np.ndarray         # z* (10,)
    fixed_point_residual: float     # |P(z*) - z*|_inf
    planned_residual: float         # |P(z_gait) - z_gait|_inf, the gait's own post-impact state
    epsilon: float

    def summary(self) -> dict:
        return {"spectral_radius": _finite(self.spectral_radius),
                "fixed_point_residual": _finite(self.fixed_point_residual),
                "planned_residual": _finite(self.planned_residual), "epsilon": self.epsilon,
                "eigenvalue_moduli": [round(float(v), 6) for v in sorted(np.abs(self.eigenvalues), reverse=True)]}


def _finite(value):
    return float(value) if value is not None and math.isfinite(value) else None


@lru_cache(maxsize=8)
def _closed_loop_rk4(degree: int, kp: float, kd: float, robot: str = DEFAULT_ROBOT) -> ca.Function:
    """One RK4 step of the IO-linearised stance closed loop of ``robot``: (x, alpha, theta, h) -> x."""
    from hzd_core.hybrid import _closed_loop_function
    from hzd_core.planar.model import planar_model

    model = planar_model(robot)
    system = _closed_loop_function(model, degree, kp, kd)
    n = model.n
    x, h = ca.SX.sym("x", 2 * n), ca.SX.sym("h")
    alpha, theta = ca.SX.sym("alpha", model.m, degree + 1), ca.SX.sym("theta", 2)

    def field(state):
        matrix, rhs, _, _ = system(state, alpha, theta)
        return ca.vertcat(state[n:], ca.solve(matrix, rhs)[:n])

    k1 = field(x)
    k2 = field(x + 0.5 * h * k1)
    k3 = field(x + 0.5 * h * k2)
    k4 = field(x + h * k3)
    step = x + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    return ca.Function("closed_loop_rk4", [x, alpha, theta, h], [step, model.swing_foot(step[:n])[1]])


class ReturnMap:
    """``P(z)``: one step of the ideal closed loop from section coordinates z (see the module docstring)."""

    def __init__(self, gait: Gait):
        from hzd_core.hybrid import impact_event
        from hzd_core.models import is_planar_biped
        from hzd_core.planar.model import planar_model

        if not is_planar_biped(gait.robot) or gait.phase.get("type") != "state_linear":
            raise ValueError("the return map uses the exact hybrid model of a planar biped and a state-phase gait")
        self.model = planar_model(gait.robot)
        gains = (gait.metrics or {}).get("output_gains") or {}
        self.alpha = np.asarray(gait.alpha, dtype=float)
        self.theta = np.asarray(gait.phase["range"], dtype=float)
        self._rk4 = _closed_loop_rk4(self.alpha.shape[1] - 1, float(gains.get("kp", 100.0)),
                                     float(gains.get("kd", 20.0)), gait.robot)
        self._reset = impact_event(self.model).reset.map
        self.max_time = 3.0 * gait.step_duration
        self.start = self.full_state(self.reduce(np.concatenate([gait.post_impact_q, gait.post_impact_dq])))

    def reduce(self, x: np.ndarray) -> np.ndarray:
        n = self.model.n
        return np.concatenate([x[REDUCED], x[n + REDUCED]])

    def full_state(self, z: np.ndarray) -> np.ndarray:
        """The state with reduced coordinates z, stance foot at the origin and at rest."""
        model, n = self.model, self.model.n
        q = np.zeros(n)
        q[REDUCED] = z[:5]
        q[:2] = -np.array(model.stance_foot(q)).ravel()
        dq = np.zeros(n)
        dq[REDUCED] = z[5:]
        jacobian = np.array(model.stance_jacobian(q))
        dq[:2] = -np.linalg.solve(jacobian[:, :2], jacobian[:, 2:] @ dq[2:])
        return np.concatenate([q, dq])

    def _step(self, x, h):
        """(x after one RK4 step of length h, swing-foot height there)."""
        step, height = self._rk4(x, self.alpha, self.theta, h)
        return np.array(step).ravel(), float(height)

    def _height(self, x) -> float:
        return float(self.model.swing_foot(x[:self.model.n])[1])

    def __call__(self, z: np.ndarray) -> np.ndarray:
        return self.step(z)[0]

    def step(self, z: np.ndarray, floor: float = 0.0) -> tuple[np.ndarray, float, float]:
        """One step from section coordinates z onto ground ``floor`` m above the stance foot's (the
        disturbance of the gait sensitivity norm; 0: flat): (z after the impact, step duration [s], step
        length [m], the swing foot's forward position at the impact). The section coordinates are relative
        to the new stance foot, so the next step starts on the new level as on flat ground."""
        x, time, armed = self.full_state(np.asarray(z, dtype=float)), 0.0, False
        height = self._height(x) - floor
        while time < self.max_time:
            candidate, new_height = self._step(x, STEP)
            new_height -= floor
            if not np.all(np.isfinite(candidate)):
                raise StepFailed("the closed loop diverged")
            if armed and new_height <= 0.0 < height:
                last = self._locate(x, height, new_height, floor)
                x_minus = self._step(x, last)[0]
                length = float(self.model.swing_foot(x_minus[:self.model.n])[0])
                return self.reduce(np.array(self._reset(x_minus)).ravel()), time + last, length
            armed = armed or new_height > GUARD_ARMING_HEIGHT
            x, height, time = candidate, new_height, time + STEP
            if x[1] < 0.3:
                raise StepFailed("fell (hip below 0.3 m)")
        raise StepFailed(f"no impact within {self.max_time:.2f} s")

    def _locate(self, x, h_low, h_high, floor: float = 0.0) -> float:
        low, high, side, s = 0.0, STEP, 0, STEP
        for _ in range(60):
            s = (low * h_high - high * h_low) / (h_high - h_low)
            h = self._step(x, s)[1] - floor
            if abs(h) < EVENT_TOLERANCE:
                return s
            if h > 0:
                low, h_low = s, h
                h_high = h_high * 0.5 if side == 1 else h_high
                side = 1
            else:
                high, h_high = s, h
                h_low = h_low * 0.5 if side == -1 else h_low
                side = -1
        return s

    def jacobian(self, z: np.ndarray, epsilon: float) -> np.ndarray:
        columns = []
        for i in range(z.size):
            delta = np.zeros_like(z)
            delta[i] = epsilon
            columns.append((self(z + delta) - self(z - delta)) / (2.0 * epsilon))
        return np.column_stack(columns)


def poincare_analysis(gait: Gait, *, epsilon: float = DEFAULT_EPSILON, newton_steps: int = 8) -> PoincareResult:
    """Fixed point, Jacobian and spectral radius of the step-to-step map; see the module docstring.

    The fixed point is refined by chord-Newton steps (the Jacobian at the planned state, reused), then
    the Jacobian is evaluated again at the refined point. Raises :class:`StepFailed` when the closed
    loop cannot complete a step from the gait's post-impact state.
    """
    step_map = ReturnMap(gait)
    z_planned = step_map.reduce(step_map.start)
    image = step_map(z_planned)
    planned_residual = float(np.abs(image - z_planned).max())
    chord = step_map.jacobian(z_planned, epsilon) - np.eye(z_planned.size)
    z, residual = z_planned, image - z_planned
    for _ in range(newton_steps):
        if np.abs(residual).max() < 1e-11:
            break
        try:
            candidate = z - np.linalg.solve(chord, residual)
            candidate_residual = step_map(candidate) - candidate
        except (np.linalg.LinAlgError, StepFailed):
            break
        if np.abs(candidate_residual).max() >= np.abs(residual).max():
            break                                   # not converging: keep the best point found
        z, residual = candidate, candidate_residual
    jacobian = step_map.jacobian(z, epsilon) if z is not z_planned else chord + np.eye(z.size)
    eigenvalues = np.linalg.eigvals(jacobian)
    return PoincareResult(spectral_radius=float(np.abs(eigenvalues).max()), eigenvalues=eigenvalues,
                          jacobian=jacobian, fixed_point=z, fixed_point_residual=float(np.abs(residual).max()),
                          planned_residual=planned_residual, epsilon=epsilon)


# ---------------------------------------------------------------------- the gait sensitivity norm
INDICATORS = ("step_duration", "step_length")


@dataclass
class GaitSensitivity:
    """Hobbelen and Wisse's gait sensitivity norm of the ideal closed loop (see :func:`gait_sensitivity_norm`)."""

    norm: float                      # ||dg/de||_2 over all steps, both indicators
    components: dict                 # per indicator: its share of the norm (same units)
    first_step: dict                 # per indicator: D, the disturbed step's own response
    spectral_radius: float           # of A, at the fixed point used
    steps_summed: int
    fixed_point_residual: float
    epsilon: float
    floor_epsilon: float
    responses: np.ndarray            # (steps_summed, 2): dg_k per unit disturbance, k = 0, 1, ...

    def summary(self) -> dict:
        return {"gait_sensitivity_norm": _finite(self.norm),
                "components": {k: _finite(v) for k, v in self.components.items()},
                "first_step": {k: _finite(v) for k, v in self.first_step.items()},
                "spectral_radius": _finite(self.spectral_radius), "steps_summed": self.steps_summed,
                "fixed_point_residual": _finite(self.fixed_point_residual), "epsilon": self.epsilon,
                "floor_epsilon": self.floor_epsilon, "disturbance": "floor height of one footstrike [m]",
                "indicators": "step duration [s], step length [m]"}


def gait_sensitivity_norm(gait: Gait, *, poincare: PoincareResult | None = None, epsilon: float = DEFAULT_EPSILON,
                          floor_epsilon: float = 1e-5, tolerance: float = 1e-12,
                          max_steps: int = 5000) -> GaitSensitivity:
    """The gait sensitivity norm (Hobbelen and Wisse, IEEE T-RO 2007) of the ideal closed loop.

    The disturbance ``e`` is the one Hobbelen and Wisse use for 2-D walkers: the floor height at one
    footstrike (a step up or down of ``e`` metres, flat again afterwards); the gait indicators ``g`` are the
    step duration and the step length. Linearised at the fixed point ``z*`` of the step-to-step map::

        dz_{k+1} = A dz_k + B e_k,    dg_k = C dz_k + D e_k

    (A: the Poincare Jacobian, B, C, D: central differences of :meth:`ReturnMap.step`), and the norm is the
    2-norm of the indicators' response to a unit disturbance at step 0 over all later steps:
    ``GSN^2 = |D|^2 + sum_{k >= 1} |C A^(k-1) B|^2`` (summed until the terms fall below ``tolerance``).
    Units: s/m and m/m added in quadrature, as in the paper. ``poincare``: an earlier
    :func:`poincare_analysis` of the same gait (its refined fixed point is reused).
    """
    step_map = ReturnMap(gait)
    poincare = poincare or poincare_analysis(gait, epsilon=epsilon)
    z = poincare.fixed_point

    def indicators(z_in, floor=0.0):
        z_next, duration, length = step_map.step(z_in, floor)
        return z_next, np.array([duration, length])

    a_columns, c_columns = [], []
    for i in range(z.size):
        delta = np.zeros_like(z)
        delta[i] = epsilon
        (zp, gp), (zm, gm) = indicators(z + delta), indicators(z - delta)
        a_columns.append((zp - zm) / (2 * epsilon))
        c_columns.append((gp - gm) / (2 * epsilon))
    a, c = np.column_stack(a_columns), np.column_stack(c_columns)
    (zp, gp), (zm, gm) = indicators(z, floor_epsilon), indicators(z, -floor_epsilon)
    b, d = (zp - zm) / (2 * floor_epsilon), (gp - gm) / (2 * floor_epsilon)
    responses = [d]
    state = b
    while len(responses) < max_steps:
        responses.append(c @ state)
        if float(responses[-1] @ responses[-1]) < tolerance and len(responses) > 10:
            break
        state = a @ state
    responses = np.array(responses)
    squares, steps = (responses ** 2).sum(axis=0), len(responses)
    return GaitSensitivity(norm=float(math.sqrt(squares.sum())),
                           components={name: float(math.sqrt(v)) for name, v in zip(INDICATORS, squares, strict=True)},
                           first_step={name: float(v) for name, v in zip(INDICATORS, d, strict=True)},
                           spectral_radius=float(np.abs(np.linalg.eigvals(a)).max()), steps_summed=steps,
                           fixed_point_residual=poincare.fixed_point_residual, epsilon=epsilon,
                           floor_epsilon=floor_epsilon, responses=responses)
