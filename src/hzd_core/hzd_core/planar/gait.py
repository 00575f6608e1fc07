"""The HZD gait NLP of a planar point-foot biped (paper eq. NLP, cost w1 ||U||^2 + w2 ||S_e||_2^2).

Transcription (FROST-like, Hermite-Simpson in separated form, ``N`` intervals, ``2N + 1`` nodes
with the interval midpoints): at every node the decision variables are ``q, dq, ddq, u, lambda``
and the closed-loop dynamics on the zero-dynamics surface are imposed as

* ``D ddq + H = B u + J_st^T lambda`` and ``J_st ddq + dJ_st dq = 0`` (pinned stance foot),
* ``ddy + kd dy + kp y = 0`` for the Bezier outputs ``y = q_a - b_alpha(tau(q))``,

so the node accelerations are exactly the input-output-linearising closed loop ``f_cl(x_k)``;
with ``y = dy = 0`` at the first node the trajectory is on ``Z_alpha``. The phase is the
normalised linearised hip position, ``tau = (c.q - theta+) / (theta- - theta+)``, with ``theta+``,
``theta-`` the values at the first and last node. Boundary conditions: the guard at the last node
(``p_sw^z = 0`` crossed downward), and periodicity THROUGH the reset map, written without any
matrix inverse: ``q_0 = R q_N - e_x p_sw^x(q_N)``, ``D(q_N) (R dq_0 - dq_N) = J_sw^T dF``,
``J_sw R dq_0 = 0``. Because ``x_0 = Delta(x_N)`` and ``x_0`` is on ``Z_alpha``, the HZD
impact-invariance condition holds. Physical bounds are the lab's (amber3m.yaml): knees 10..80 deg,
joint speeds 2 rad/s, stance force 300 N in the friction cone (0.6), step time 0.3..1.2 s, hip speed
0.3..1 m/s at every node, pitch -0.05..0.15 rad; plus torques 60 N m, the swing foot above the ground
(3 cm at mid-step, ASSUMPTION), the old stance foot lifting off, the impact impulse in the friction
cone and a downward impact speed of at least MIN_IMPACT_SPEED (no grazing impact).

Cost. ``torque_cost = (1 / (T m u_ref^2)) int ||u||^2 dt``: the time- and joint-mean squared
torque in units of ``u_ref = TORQUE_REFERENCE`` = 4 N m (Simpson quadrature on the nodes). With
this unit the two terms are of similar magnitude at the (1, 1) optimum (about 8 and 14), as the
paper's footnote asks of w1 = w2 = 1. The saltation term is the extended saltation matrix at the
pre-impact node with ``F- = (dq_N, ddq_N)``, ``F+ = (dq_0, ddq_0)`` and an exact ``J_Delta``: the
impact Jacobian ``M = d(dq+, dF)/d(q-, dq-)`` is a block of decision variables defined by the
implicit-function equations ``K(q_N) M = -dG/dx`` (no inverse, no finite differences), and
``S_e / kappa`` is lifted as a block of variables. ``||S_e||_2`` is not smooth; the solver
minimises the squared Schatten-2p norm ``trace((S_e^T S_e)^p)^(1/p) >= sigma_max^2`` (p = 8), whose
exact Hessian is supplied in closed form (:mod:`hzd_core.trajopt.schatten`); everything else is
differentiated by CasADi. The true largest singular value of the result is reported
(:func:`hzd_core.planar.planning.gait_metrics`); the benchmark shows p = 16 moves the optimum by < 1 %.

Accuracy. As in FROST, ``y = dy = 0`` and the stance-foot position/velocity are imposed at the first
node and their second derivatives at every node, so between nodes they drift by the collocation error
(at 21 nodes about 1e-3 rad for ``y`` and 1e-4 m for the stance foot); imposing them at every node
too would over-determine the Hermite-Simpson transcription. Every NLP constraint (dynamics, defects,
guard, periodicity through the reset, bounds) holds to the IPOPT tolerance (1e-9).

Building. The constraints are written per piece, as small SX Functions: one node (dynamics, stance,
outputs, friction, swing height), one interval (the Hermite-Simpson defects) and the boundary (phase,
guard, periodicity, impact Jacobian, saltation). Their Jacobians and Lagrangian Hessians are derived
on the pieces and mapped over the nodes and intervals (:mod:`hzd_core.trajopt.assembly`): the same
derivatives as differentiating the whole NLP, built in ~0.25 s instead of 2 s (with common
subexpression elimination of the node's derivatives, which makes every evaluation faster), as MX graphs
small enough to be kept in the on-disk NLP cache (:mod:`hzd_core.trajopt.nlp_cache`; a cold process
loads them in ~0.15 s). The weights are NLP parameters, so one built problem serves every (w1, w2).

Solving. IPOPT with the exact Hessian and MUMPS (AMD ordering). Without an initial guess the solve is
a continuation: the torque-only gait from a guess shaped like the lab's published gait, then the
requested weights warm-started from it (primal and dual), see :meth:`PlanarGaitProblem.solve`. The
first stage does not depend on the weights; a problem keeps it, so a warm planner process solves
only the second.
"""

from __future__ import annotations

import importlib.util
import math
import threading
from functools import lru_cache
from pathlib import Path

import casadi as ca
import numpy as np

from hzd_core.hybrid import output_derivatives, reset_configuration, swing_foot_impact
from hzd_core.impact import lifted_saltation_top
from hzd_core.planar.model import PlanarBipedModel, amber_model
from hzd_core.trajopt.assembly import NOT_A_CONSTRAINT, ConstraintRows, PieceAssembly, add_collocation_intervals, split
from hzd_core.trajopt.layout import VariableLayout
from hzd_core.trajopt.schatten import schatten_squared
from hzd_core.trajopt.solve import GaitNlp, GaitSolution, IterationReporter, gait_solution, run_ipopt

TORQUE_REFERENCE = 4.0       # N m, the torque unit of the normalised torque cost
DEFAULT_INTERVALS = 10
DEFAULT_GAINS = (100.0, 20.0)   # (kp, kd) of the output dynamics ddy + kd dy + kp y = 0
MIN_IMPACT_SPEED = 0.05      # m/s, swing foot must cross the guard at least this fast (ASSUMPTION)
MIN_PHASE_SPAN = 0.05        # m, theta- - theta+ (phase must advance)
WIDE = 1e3
IPOPT_TOLERANCE = 1e-8       # overall NLP error; constraints are held to 1e-9 (constr_viol_tol)

# The NLP's CasADi Functions are cached on disk by the content of the model file and of the code that
# builds them (these modules), so an edit of either is a new entry; bump the version for anything else.
FORMULATION_VERSION = 1
_FORMULATION_MODULES = ("hzd_core.trajopt.assembly", "hzd_core.trajopt.layout", "hzd_core.trajopt.schatten",
                        "hzd_core.hybrid", "hzd_core.impact", "hzd_core.saltation", "hzd_core.bezier",
                        "hzd_core.dynamics", "hzd_core.planar.model")
_FORMULATION_SOURCES = (Path(__file__).resolve(), *(Path(importlib.util.find_spec(name).origin).resolve()
                                                     for name in _FORMULATION_MODULES))
MAX_KEPT_STAGES = 8          # torque-only continuation stages kept per problem (one per distinct targets)
FUNCTION_NAMES = ("nlp", "jac_g", "grad_f", "hess_lag", "torque_cost", "surrogate", "constraints", "lifted_values")


class PlanarGaitProblem(GaitNlp):
    """The gait NLP, built once per (model, intervals, p, gains); solve it for any weights/targets.

    The weights are parameters of the NLP (``p = (w1, w2, kappa)``), so one built problem serves every
    weighting. The CasADi Functions of the NLP come from the on-disk cache of
    :mod:`hzd_core.trajopt.nlp_cache` when it holds them for this model file and formulation (``cache``),
    else they are built (about 0.25 s) and stored there (as long again).
    """

    def __init__(self, model: PlanarBipedModel, *, num_intervals: int = DEFAULT_INTERVALS, schatten_p: int = 8,
                 gains=DEFAULT_GAINS, cache: bool = True):
        if schatten_p < 1:
            raise ValueError(f"schatten_p must be a positive integer, got {schatten_p}")
        self.model = model
        self.num_intervals = int(num_intervals)
        self.num_nodes = 2 * self.num_intervals + 1
        self.schatten_p = int(schatten_p)
        self.kp, self.kd = (float(g) for g in gains)
        self.layout = self._variable_layout()
        self._box_bounds()
        self.cache_status = "off"            # "hit", "miss" (built and stored), "off" (built, not stored)
        functions, rows = self._functions(cache)
        self.constraints = rows
        self.lbg, self.ubg = rows.bounds()
        self.nlp_function = functions["nlp"]
        self.hessian_function = functions["hess_lag"]
        self.torque_cost_fn = functions["torque_cost"]
        self.surrogate_fn = functions["surrogate"]
        self.constraint_fn = functions["constraints"]
        self._lifted = functions["lifted_values"]
        self._lock = threading.Lock()
        self._torque_stages: dict = {}       # converged (1, 0) continuation stages, by targets (see _solve)
        self._reporter = IterationReporter(self.layout.size, self.lbg.size, 3, self.lbg, self.ubg)
        ipopt = {"print_level": 0, "sb": "yes", "linear_solver": "mumps", "tol": IPOPT_TOLERANCE,
                 "constr_viol_tol": 1e-9, "max_iter": 1000, "mu_strategy": "adaptive", "hessian_approximation": "exact",
                 "mumps_pivot_order": 0}   # AMD ordering: about 2x faster than MUMPS' default here
        # The derivatives are built once and shared by both solvers. No lam_p: nothing reads the
        # parameters' multipliers, and computing them makes nlpsol build the Lagrangian's gradient in p
        # (0.2 s a solver).
        common = {"iteration_callback": self._reporter, "print_time": False, "calc_lam_p": False,
                  "no_nlp_grad": True, "hess_lag": functions["hess_lag"], "jac_g": functions["jac_g"],
                  "grad_f": functions["grad_f"]}
        self.solver = ca.nlpsol("planar_gait", "ipopt", self.nlp_function, {**common, "ipopt": ipopt})
        # Continuation stages start from a converged neighbour: reuse its multipliers, small barrier.
        self.warm_solver = ca.nlpsol("amber_gait_warm", "ipopt", self.nlp_function, {**common, "ipopt": {
            **ipopt, "warm_start_init_point": "yes", "mu_init": 1e-3, "warm_start_bound_push": 1e-6,
            "warm_start_mult_bound_push": 1e-6}})

    # ------------------------------------------------------------------ build
    def _variable_layout(self) -> VariableLayout:
        n, m, K = self.model.n, self.model.m, self.num_nodes
        layout = VariableLayout()
        for name, rows in (("q", n), ("dq", n), ("ddq", n), ("u", m), ("lambda", 2)):
            layout.add(name, rows, K)
        layout.add("T", 1)
        layout.add("alpha", m, 6)
        layout.add("theta", 2)          # (theta+, theta-)
        layout.add("impulse", 2)
        # The impact does not depend on the hip position (x, z), so those columns of M are zero; with
        # the x-shift in the reset, the x column of S_e is zero too. Both are left out of the lifting.
        layout.add("impact_jacobian", n + 2, len(impact_columns(n)))
        layout.add("S_scaled", 2 * n, 2 * n)       # S_e / kappa without its zero x column
        return layout

    def _functions(self, cache: bool) -> tuple[dict, ConstraintRows]:
        """The NLP's Functions and constraint rows: from the disk cache, or built (and then stored)."""
        if not cache:
            return self._build()
        from hzd_core.trajopt import nlp_cache

        key = nlp_cache.cache_key(
            "planar_gait", model_file=self.model.model_file, sources=_FORMULATION_SOURCES,
            options={"num_intervals": self.num_intervals, "schatten_p": self.schatten_p, "gains": [self.kp, self.kd],
                     "version": FORMULATION_VERSION})

        def build():
            functions, rows = self._build()
            return functions, rows.to_dict()

        functions, metadata, self.cache_status = nlp_cache.load_or_build(key, build, names=FUNCTION_NAMES)
        return functions, ConstraintRows.from_dict(metadata)

    def _build(self) -> tuple[dict, ConstraintRows]:
        """Build the NLP from its pieces (:mod:`hzd_core.trajopt.assembly`): nodes, intervals, boundary."""
        model, layout = self.model, self.layout
        n, m, K, N = model.n, model.m, self.num_nodes, self.num_intervals
        x, parameters = ca.MX.sym("x", layout.size), ca.MX.sym("p", 3)     # p = (w1, w2, kappa)
        w1, w2, kappa = parameters[0], parameters[1], parameters[2]
        index = {name: layout.indices(name) for name in layout.names()}
        rows = ConstraintRows()
        assembly = PieceAssembly(x, parameters)
        bounds = model.bounds

        # Every node: dynamics, pinned stance foot, output dynamics, friction cone, swing-foot height.
        node_rows = []
        margin = bounds.get("swing_margin", 0.0)
        for k in range(K):
            block = [rows.add("dynamics", n), rows.add("stance_acceleration", 2), rows.add("output_dynamics", m),
                     rows.add("friction", 2, -ca.inf, 0.0)]
            if 0 < k < K - 1:
                # every interior node clears the ground by a margin (else the saltation term drives the
                # optimum onto a scuffing swing foot), the middle one by the mid-step clearance
                clearance = max(bounds.get("swing_clearance", 0.0), margin) if k == K // 2 else margin
                block.append(rows.add("swing_height", 1, clearance, ca.inf))
            else:
                block.append([NOT_A_CONSTRAINT])
            node_rows.append(np.concatenate(block))
        node_columns = [np.concatenate([index[name][:, k] for name in ("q", "dq", "ddq", "u", "lambda")]
                                       + [index["alpha"].ravel(order="F"), index["theta"]]) for k in range(K)]
        assembly.add("node", self._node_constraints(), columns=node_columns, rows=node_rows)

        # Every interval: Hermite-Simpson collocation and midpoint interpolation of q and dq.
        add_collocation_intervals(assembly, rows, index, n=n, intervals=N)

        # The step's ends: phase, guard, periodicity through the reset, impact Jacobian, saltation matrix.
        boundary, boundary_groups = self._boundary_constraints()
        boundary_rows = np.concatenate([rows.add(group, size, lower, upper)
                                        for group, size, lower, upper in boundary_groups])
        ends = [index[name][:, k] for k in (0, K - 1) for name in ("q", "dq", "ddq")]
        boundary_columns = np.concatenate(ends + [index["T"], index["alpha"].ravel(order="F"), index["theta"],
                                                  index["impulse"], index["impact_jacobian"].ravel(order="F"),
                                                  index["S_scaled"].ravel(order="F")])
        assembly.add("boundary", boundary, columns=[boundary_columns], rows=[boundary_rows])

        # Cost. composite Simpson on the knots and midpoints: [1, 4, 2, 4, ..., 2, 4, 1] / (6 N) = (1/T) int dt
        simpson = np.full(K, 2.0)
        simpson[1::2] = 4.0
        simpson[0] = simpson[-1] = 1.0
        simpson /= 6.0 * N
        U = ca.reshape(x[index["u"].ravel(order="F").tolist()], m, K)
        torque_cost = ca.mtimes(ca.sum1(U**2), ca.DM(simpson)) / (m * TORQUE_REFERENCE**2)
        shape = index["S_scaled"].shape
        s_top = ca.reshape(x[index["S_scaled"].ravel(order="F").tolist()], *shape)
        bottom = ca.horzcat(ca.MX.zeros(1, shape[1] - 1), 1 / kappa)
        phi, _, _ = schatten_squared(s_top, bottom, self.schatten_p, hessian=False)
        surrogate_squared = kappa**2 * phi
        objective = w1 * torque_cost + w2 * surrogate_squared

        # Exact Hessian of the Lagrangian: the pieces' blocks, the torque cost's constant diagonal, and the
        # surrogate's closed form (hzd_core.trajopt.schatten; AD of it would be ~10x larger).
        lam_f, lam_g = ca.MX.sym("lam_f"), ca.MX.sym("lam_g", rows.size)
        u_index = index["u"].ravel(order="F")
        torque_curvature = np.repeat(2.0 * simpson / (m * TORQUE_REFERENCE**2), m)     # d2 cost / du2, column-major U
        order = np.argsort(u_index)
        torque_hessian = ca.MX(ca.Sparsity.triplet(layout.size, layout.size, u_index[order].tolist(),
                                                   u_index[order].tolist()),
                               lam_f * w1 * ca.DM(torque_curvature[order]))
        hessian = assembly.hessian(lam_g) + torque_hessian + self._surrogate_hessian(x, parameters, lam_f, index)

        g = assembly.constraints(rows.size)
        g_with_jacobian, jacobian = assembly.constraints_and_jacobian(rows.size)
        functions = {
            "nlp": ca.Function("amber_gait_nlp", [x, parameters], [objective, g], ["x", "p"], ["f", "g"]),
            "jac_g": ca.Function("nlp_jac_g", [x, parameters], [g_with_jacobian, jacobian], ["x", "p"],
                                 ["g", "jac_g_x"]),
            "grad_f": ca.Function("nlp_grad_f", [x, parameters], [objective, ca.gradient(objective, x)], ["x", "p"],
                                  ["f", "grad_f_x"]),
            "hess_lag": ca.Function("nlp_hess_l", [x, parameters, lam_f, lam_g], [hessian],
                                    ["x", "p", "lam_f", "lam_g"], ["triu_hess_gamma_x_x"]),
            "torque_cost": ca.Function("torque_cost", [x], [torque_cost]),
            "surrogate": ca.Function("surrogate", [x, parameters], [ca.sqrt(surrogate_squared)]),
            "constraints": ca.Function("constraints", [x, parameters], [g]),
            "lifted_values": _lifted_values_function(model, self.schatten_p),
        }
        return functions, rows

    def _node_constraints(self) -> ca.Function:
        """One node: w = (q, dq, ddq, u, lambda, vec(alpha), theta) -> the node's constraints (p unused)."""
        model, n, m = self.model, self.model.n, self.model.m
        mu = model.bounds["friction_coefficient"]
        w, parameters = ca.SX.sym("w", 3 * n + m + 2 + 6 * m + 2), ca.SX.sym("p", 3)
        q, dq, ddq, u, lam, alpha, theta = split(w, [n, n, n, m, 2, 6 * m, 2])
        alpha = ca.reshape(alpha, m, 6)
        (y, dy, ddy), _ = output_derivatives(model, alpha, theta[0], theta[1], q, dq, ddq)
        constraints = ca.vertcat(
            model.mass_matrix(q) @ ddq + model.bias(q, dq) - ca.DM(model.B) @ u - model.stance_jacobian(q).T @ lam,
            model.stance_jacobian(q) @ ddq + model.stance_drift(q, dq),
            ddy + self.kd * dy + self.kp * y,
            lam[0] - mu * lam[1], -lam[0] - mu * lam[1],
            model.swing_foot(q)[1])
        return ca.Function("node_constraints", [w, parameters], [constraints])

    def _boundary_constraints(self) -> tuple[ca.Function, list]:
        """The step's ends -> (Function, [(group, size, lower, upper)] in output order)."""
        model, n, m = self.model, self.model.n, self.model.m
        kept = impact_columns(n)
        mu = model.bounds["friction_coefficient"]
        w, parameters = ca.SX.sym("w", 6 * n + 1 + 6 * m + 2 + 2 + (n + 2) * len(kept) + 4 * n * n), ca.SX.sym("p", 3)
        q0, dq0, ddq0, qN, dqN, ddqN, T, alpha, theta, impulse, sensitivity_kept, s_top = split(
            w, [n] * 6 + [1, 6 * m, 2, 2, (n + 2) * len(kept), 4 * n * n])
        alpha = ca.reshape(alpha, m, 6)
        sensitivity_kept = ca.reshape(sensitivity_kept, n + 2, len(kept))
        s_top = ca.reshape(s_top, 2 * n, 2 * n)
        kappa = parameters[2]
        sensitivity = ca.SX(n + 2, 2 * n)
        sensitivity[:, kept] = sensitivity_kept
        groups = []

        def add(group, expression, lower=0.0, upper=None):
            expression = ca.vec(expression)
            groups.append((group, expression, lower, upper))

        c = ca.DM(model.phase_coefficients)
        (y0, dy0, _), _ = output_derivatives(model, alpha, theta[0], theta[1], q0, dq0)
        add("zero_dynamics_start", ca.vertcat(y0, dy0))
        add("phase_range", ca.vertcat(theta[0] - ca.dot(c, q0), theta[1] - ca.dot(c, qN)))
        add("phase_advances", theta[1] - theta[0], MIN_PHASE_SPAN, ca.inf)
        relabel = ca.DM(model.relabel)
        add("periodicity_q", q0 - reset_configuration(model, qN))
        dq_plus = relabel @ dq0                   # post-impact velocity before relabelling
        impact = swing_foot_impact(model)
        impact_residual, residual_jacobian = impact.residual(qN, dqN, dq_plus, impulse)
        add("periodicity_dq", impact_residual)
        add("guard", model.swing_foot(qN)[1])
        add("guard_crossing", (model.swing_jacobian(qN) @ dqN)[1], -ca.inf, -MIN_IMPACT_SPEED)
        add("lift_off", (model.swing_jacobian(q0) @ dq0)[1], 0.0, ca.inf)
        add("impulse_cone", ca.vertcat(impulse[0] - mu * impulse[1], -impulse[0] - mu * impulse[1]), -ca.inf, 0.0)
        step_length = model.swing_foot(qN)[0] - model.stance_foot(qN)[0]
        add("step_length", step_length, 0.0, ca.inf)
        add("mean_speed", step_length / T, *model.bounds["hip_forward_velocity"])
        # Exact impact Jacobian: K(q-) M = -dG/d(q-, dq-), G(q-, dq-; dq+, dF) = impact_residual.
        assert residual_jacobian[:, [0, 1]].nnz() == 0, "the impact must not depend on the hip position"
        add("impact_jacobian", impact.kkt(qN) @ sensitivity_kept + residual_jacobian[:, kept])
        # Reset-map Jacobian J_Delta from M, then the extended saltation matrix (the guard-crossing row above
        # keeps J_h^T F- = dp_sw^z/dt away from zero: no grazing impact).
        s_exact = _saltation_top(model, qN, dqN, ddqN, dq0, ddq0, sensitivity)
        add("saltation", s_top - s_exact[:, 1:] / kappa)
        function = ca.Function("boundary_constraints", [w, parameters], [ca.vertcat(*[e for _, e, _, _ in groups])])
        return function, [(group, e.shape[0], lower, upper) for group, e, lower, upper in groups]

    def _surrogate_hessian(self, x, parameters, lam_f, index) -> ca.MX:
        """Upper triangle of lam_f w2 kappa^2 d2 phi / dS2 placed at the S_scaled block (closed form, MX)."""
        w2, kappa = parameters[1], parameters[2]
        block = index["S_scaled"].ravel(order="F")
        shape = index["S_scaled"].shape
        s_top = ca.reshape(x[block.tolist()], *shape)
        bottom = ca.horzcat(ca.MX.zeros(1, shape[1] - 1), 1 / kappa)
        _, _, phi_hessian = schatten_squared(s_top, bottom, self.schatten_p)
        size = block.size
        selector = ca.DM(ca.Sparsity.triplet(size, self.layout.size, list(range(size)), block.tolist()), 1.0)
        return ca.triu(ca.mtimes([selector.T, lam_f * w2 * kappa**2 * phi_hessian, selector]))

    def _box_bounds(self):
        model, layout, K = self.model, self.layout, self.num_nodes
        b = model.bounds
        lower, upper = np.full(layout.size, -WIDE), np.full(layout.size, WIDE)
        idx = {name: i for i, name in enumerate(model.coordinates)}
        q_low = np.array([-WIDE, 0.3, b["pitch"][0], 0, 0, 0, 0])
        q_high = np.array([WIDE, 1.2, b["pitch"][1], 0, 0, 0, 0])
        for name in model.actuated:
            low, high = model.limits["position"][name]
            if name.startswith("q_knee"):
                low, high = max(low, b["knee"][0]), min(high, b["knee"][1])
            # the controller's hardware safety clamps (amber3m.yaml safety) must hold on the gait too,
            # or the robot is put into damping at the first tick
            safe_low, safe_high = model.params.get("safety", {}).get(name.rstrip("RL"), (-WIDE, WIDE))
            low, high = max(low, safe_low), min(high, safe_high)
            q_low[idx[name]], q_high[idx[name]] = low, high
        v_max = b["joint_velocity"][1]
        dq_low = np.array([b["hip_forward_velocity"][0], -WIDE, -WIDE] + [b["joint_velocity"][0]] * 4)
        dq_high = np.array([b["hip_forward_velocity"][1], WIDE, WIDE] + [v_max] * 4)
        torque = model.limits["torque"]
        grf_low, grf_high = b["stance_grf"]
        for name, low, high in (("q", q_low, q_high), ("dq", dq_low, dq_high)):
            layout.set(lower, name, np.tile(low[:, None], (1, K)))
            layout.set(upper, name, np.tile(high[:, None], (1, K)))
        layout.set(lower, "u", -torque)
        layout.set(upper, "u", torque)
        # the stance normal force keeps a margin above lift-off (a fraction of the weight, ASSUMPTION in the yaml)
        min_normal = b.get("min_normal_force_fraction", 0.0) * model.total_mass * model.gravity
        layout.set(lower, "lambda", np.tile(np.array([[grf_low], [min_normal]]), (1, K)))
        layout.set(upper, "lambda", grf_high)
        layout.set(lower, "T", b["step_time"][0])
        layout.set(upper, "T", b["step_time"][1])
        for name in ["impulse", "impact_jacobian", "S_scaled"]:
            layout.set(lower, name, -np.inf)
            layout.set(upper, name, np.inf)
        self.lbx, self.ubx = lower, upper

    # ------------------------------------------------------------------ guess
    def reference_guess(self, *, step_duration=None, step_length=None) -> np.ndarray:
        """An initial guess shaped like the lab's published gait (0.665 s, p_hip -0.244..0.186 m)."""
        model, layout, K = self.model, self.layout, self.num_nodes
        reference = model.reference_gait
        duration = step_duration or reference["step_duration"]
        start, end = reference["p_hip_range"]
        if step_length is not None:
            scale = step_length / (end - start)
            start, end = start * scale, end * scale
        tau_fine = np.linspace(0.0, 1.0, 401)
        q_fine = np.array([self._guess_configuration(model, tau, start, end) for tau in tau_fine])
        t_fine = tau_fine * duration
        dq_fine = np.gradient(q_fine, t_fine, axis=0)
        ddq_fine = np.gradient(dq_fine, t_fine, axis=0)
        tau_nodes = np.linspace(0.0, 1.0, K)
        pick = np.rint(tau_nodes * 400).astype(int)
        q, dq, ddq = q_fine[pick].T, dq_fine[pick].T, ddq_fine[pick].T
        flat = np.zeros(layout.size)
        u, lam = np.zeros((model.m, K)), np.zeros((2, K))
        for k in range(K):
            actuation = np.hstack([model.B, np.array(model.stance_jacobian(q[:, k])).T])
            need = np.array(model.mass_matrix(q[:, k]) @ ddq[:, k] + model.bias(q[:, k], dq[:, k])).ravel()
            solution = np.linalg.lstsq(actuation, need, rcond=None)[0]
            u[:, k], lam[:, k] = solution[:model.m], solution[model.m:]
        for name, value in (("q", q), ("dq", dq), ("ddq", ddq), ("u", u), ("lambda", lam)):
            layout.set(flat, name, value)
        layout.set(flat, "T", duration)
        theta_range = (model.phase_value(q[:, 0]), model.phase_value(q[:, -1]))
        layout.set(flat, "theta", theta_range)
        basis = np.array([[math.comb(5, j) * t**j * (1 - t) ** (5 - j) for j in range(6)] for t in tau_fine])
        alpha = np.linalg.lstsq(basis, q_fine[:, model.actuated_index], rcond=None)[0].T
        layout.set(flat, "alpha", alpha)
        flat = np.clip(flat, self.lbx, self.ubx)
        self.fill_lifted(flat, self.saltation_scale(flat))
        return flat

    @staticmethod
    def _guess_configuration(model, tau, start, end, pitch=0.05):
        """Stance leg tracks p_hip linearly; swing leg moves from the old stance pose to the new one."""
        thigh, shin = model.params["thigh"]["length"], model.params["shin"]["length"]
        leg = thigh + shin

        def stance_pose(p_hip, knee):
            return (p_hip - shin * knee) / leg - pitch, knee

        knee_stance = 0.25 + 0.05 * math.sin(math.pi * tau)
        hip_r, knee_r = stance_pose(start + (end - start) * tau, knee_stance)
        hip_start, knee_start = stance_pose(end, 0.25)     # swing leg at tau = 0 (was stance at tau = 1)
        hip_end, knee_end = stance_pose(start, 0.25)       # swing leg at tau = 1 (next stance at tau = 0)
        # linear blend and a knee bump with non-zero end slopes: the swing foot lifts off at the
        # start and strikes the ground with a downward speed at the end (no grazing impact)
        hip_l = hip_start + (hip_end - hip_start) * tau
        knee_l = knee_start + (knee_end - knee_start) * tau + 0.5 * math.sin(math.pi * tau)
        q = np.array([0.0, 0.0, pitch, hip_r, knee_r, hip_l, knee_l])
        foot = np.array(model.stance_foot(q)).ravel()
        q[0], q[1] = -foot[0], -foot[1]
        return q

    def saltation_scale(self, flat) -> float:
        """kappa for a guess: its ||S_e||_2, so the lifted powers of S_e / kappa start O(1)."""
        s_top = self._lifted_values(flat, 1.0)[2]
        matrix = np.vstack([np.array(s_top), np.eye(1, s_top.shape[1], s_top.shape[1] - 1)])
        return max(float(np.linalg.svd(matrix, compute_uv=False)[0]), 1.0)

    def _lifted_values(self, flat, kappa):
        layout, K = self.layout, self.num_nodes
        q, dq, ddq = (layout.get(flat, name) for name in ("q", "dq", "ddq"))
        return self._lifted(q[:, K - 1], dq[:, K - 1], ddq[:, K - 1], dq[:, 0], ddq[:, 0], kappa)

    def fill_lifted(self, flat, kappa) -> None:
        """Set the lifted variables (impulse, M, S_e/kappa, powers) consistently with the trajectory."""
        layout = self.layout
        values = self._lifted_values(flat, kappa)
        layout.set(flat, "impulse", np.array(values[0]).ravel())
        layout.set(flat, "impact_jacobian", np.array(values[1]))
        layout.set(flat, "S_scaled", np.array(values[2]))

    # ------------------------------------------------------------------ solve
    def solve(self, *, w1: float, w2: float, guess=None, step_duration=None, step_length=None, speed=None,
              time_limit: float = 60.0, progress=None, multipliers=None, kappa=None) -> GaitSolution:
        """Solve for the weights (w1, w2) and the optional targets.

        With a ``guess`` one IPOPT run from it: warm-started with ``multipliers`` ``(lam_x, lam_g)`` when
        given (a solved neighbour's, e.g. a library entry's), with the saltation scale ``kappa`` (default:
        the guess's own, :meth:`saltation_scale`).

        Without a ``guess`` the solve is a two-stage continuation: the torque-only HZD gait (1, 0) from
        the reference guess, then the requested weights from that gait. The saltation cost is strongly
        non-convex; starting it from the torque-optimal gait finds the better basin reliably (a direct
        start from the reference guess sometimes ends in a local minimum that is worse in both terms).
        Iterations of both stages are summed. The first stage does not depend on the weights: a problem
        keeps it per targets (:meth:`_torque_stage`), and a later request reuses it (its stage record says
        ``reused``; its wall time is then not this request's).
        """
        with self._lock:     # one IPOPT instance per problem: solves of one problem are serialised
            if guess is not None:
                bounds = self.bounds_for(step_duration=step_duration, step_length=step_length, speed=speed)
                return self._run(w1, w2, guess, *bounds, time_limit, progress, multipliers, kappa=kappa)
            return self._solve(w1, w2, step_duration, step_length, speed, time_limit, progress)

    def _solve(self, w1, w2, step_duration, step_length, speed, time_limit, progress) -> GaitSolution:
        bounds = self.bounds_for(step_duration=step_duration, step_length=step_length, speed=speed)
        if step_length is None and speed is not None and step_duration is not None:
            step_length = speed * step_duration
        targets = (step_duration, step_length, speed)
        if w2 == 0:
            return self._run(w1, w2, self.reference_guess(step_duration=step_duration, step_length=step_length),
                             *bounds, time_limit, progress)
        first, reused = self._torque_stage(targets, bounds, time_limit, progress)
        guess, multipliers = first.variables, first.multipliers
        if not first.converged:
            guess, multipliers = self.reference_guess(step_duration=step_duration, step_length=step_length), None
        spent = 0.0 if reused else first.wall_time       # this request's time in the first stage
        offset = first.iterations + 1
        shifted = None if progress is None else (
            lambda i, f, inf, elapsed: progress(i + offset, f, inf, elapsed + spent))
        second = self._run(w1, w2, guess, *bounds, max(time_limit - spent, 1e-3), shifted, multipliers,
                           kappa=first.kappa if first.converged else None)
        second.iterations += first.iterations
        second.wall_time += spent
        second.stages = [{"weights": [1.0, 0.0], "status": first.status, "iterations": first.iterations,
                          "wall_time": first.wall_time, "reused": reused},
                         {"weights": [float(w1), float(w2)], "status": second.status,
                          "iterations": second.iterations - first.iterations,
                          "wall_time": second.wall_time - spent}]
        return second

    def _torque_stage(self, targets, bounds, time_limit, progress) -> tuple[GaitSolution, bool]:
        """The continuation's first stage, the torque-only gait (1, 0) from the reference guess for ``targets``.

        It does not depend on the requested weights, so a converged one is kept for the life of the
        problem and every later request with the same targets starts from it: the same optimum as
        solving it again, in half the time. Returns ``(stage, reused)``.
        """
        kept = self._torque_stages.get(targets)
        if kept is not None:
            return kept, True
        step_duration, step_length, _ = targets
        guess = self.reference_guess(step_duration=step_duration, step_length=step_length)
        first = self._run(1.0, 0.0, guess, *bounds, time_limit, progress)
        if first.converged:
            if len(self._torque_stages) >= MAX_KEPT_STAGES:
                self._torque_stages.pop(next(iter(self._torque_stages)))      # the oldest
            self._torque_stages[targets] = first
        return first, False

    def forget_kept_stages(self) -> None:
        """Drop the kept first stages: the next solve runs the whole continuation (benchmarks time that)."""
        with self._lock:
            self._torque_stages.clear()

    def warm_up(self, time_limit: float = 60.0) -> str:
        """Solve the first continuation stage of a request without targets now (a planner process does
        this at start, so that its first request runs only what depends on the request's weights).
        Returns the stage's solver status."""
        with self._lock:
            bounds = self.bounds_for()
            stage, _ = self._torque_stage((None, None, None), bounds, time_limit, None)
            if stage.converged:
                # The first solve of an IPOPT instance in a process is 0.1-0.3 s slower (allocations, page
                # faults). Make the continuation solver's first solve here: the stage again from itself with its
                # own multipliers (a few iterations; nothing of it is kept).
                self._run(1.0, 0.0, stage.variables, *bounds, time_limit, None, stage.multipliers, kappa=stage.kappa)
            return stage.status

    def _run(self, w1, w2, guess, lbx, ubx, lbg, ubg, time_limit, progress, multipliers=None,
             kappa=None) -> GaitSolution:
        guess = np.array(guess, dtype=float)
        kappa = self.saltation_scale(guess) if kappa is None else kappa
        self.fill_lifted(guess, kappa)
        parameters, bounds = np.array([w1, w2, kappa]), (lbx, ubx, lbg, ubg)
        run = run_ipopt((self.solver, self.warm_solver), self._reporter, guess=guess, parameters=parameters,
                        bounds=bounds, time_limit=time_limit, progress=progress, multipliers=multipliers)
        theta = self.layout.get(run.variables, "theta")
        return gait_solution(self.layout, run, self.num_nodes, theta_range=(float(theta[0]), float(theta[1])),
                             torque_cost=float(self.torque_cost_fn(run.variables)),
                             saltation_surrogate=float(self.surrogate_fn(run.variables, parameters)),
                             residuals=self.residuals(run.variables, parameters, bounds), kappa=float(kappa))


@lru_cache(maxsize=4)
def _lifted_values_function(model: PlanarBipedModel, schatten_p: int) -> ca.Function:
    """Numeric values of the lifted saltation variables for a given pre/post-impact node."""
    n = model.n
    qN, dqN, ddqN = ca.SX.sym("qN", n), ca.SX.sym("dqN", n), ca.SX.sym("ddqN", n)
    dq0, ddq0, kappa = ca.SX.sym("dq0", n), ca.SX.sym("ddq0", n), ca.SX.sym("kappa")
    impact = swing_foot_impact(model)
    # the impulse of the plastic impact at (q-, dq-): exact at a feasible point, a consistent guess elsewhere
    impulse = impact.post_impact(qN, dqN)[1]
    sensitivity = -ca.solve(impact.kkt(qN), impact.residual(qN, dqN, ca.DM(model.relabel) @ dq0, impulse)[1])
    # a guess may graze the guard: floor the rate there (the NLP's guard-crossing row forbids it at the optimum)
    s_top = _saltation_top(model, qN, dqN, ddqN, dq0, ddq0, sensitivity, rate_floor=1e-3)[:, 1:] / kappa
    return ca.Function("lifted_values", [qN, dqN, ddqN, dq0, ddq0, kappa],
                       [impulse, sensitivity[:, impact_columns(n)], s_top])


def _saltation_top(model: PlanarBipedModel, qN, dqN, ddqN, dq0, ddq0, impact_jacobian, *, rate_floor=None):
    """[S, S_g] of the extended saltation matrix from the impact Jacobian ``d(dq+, dF)/d(q-, dq-)``."""
    return lifted_saltation_top(position_reset=lambda q: reset_configuration(model, q),
                                guard_height=lambda q: model.swing_foot(q)[1], relabel=model.relabel, q_minus=qN,
                                F_minus=ca.vertcat(dqN, ddqN), F_plus=ca.vertcat(dq0, ddq0),
                                impact_jacobian=impact_jacobian, rate_floor=rate_floor)




def impact_columns(n: int) -> list[int]:
    """State columns (q, dq) on which the impact depends: all but the hip position x, z."""
    return [i for i in range(2 * n) if i not in (0, 1)]


def gait_problem(model: PlanarBipedModel | None = None, *, num_intervals: int = DEFAULT_INTERVALS,
                 schatten_p: int = 8) -> PlanarGaitProblem:
    """The gait NLP for ``model`` (default AMBER-3M), once per process and size (from the NLP cache if it holds it)."""
    return _cached_problem(model or amber_model(), int(num_intervals), int(schatten_p))


@lru_cache(maxsize=4)
def _cached_problem(model: PlanarBipedModel, num_intervals: int, schatten_p: int) -> PlanarGaitProblem:
    return PlanarGaitProblem(model, num_intervals=num_intervals, schatten_p=schatten_p)
