"""The 3D gait NLP of a flat-foot biped (partial HZD, paper Sec. IV-B), cost w1 ||U||^2 + w2 ||S_e||_2^2.

One domain: the right sole flat on the ground (6 holonomic constraints), the left leg swinging,
then a flat-foot plastic impact of the left sole and the mirror relabelling R (swap the legs,
negate the lateral coordinates), so a periodic orbit is a two-step gait with mirrored legs.

On point feet (``FlatFootModel.foot == "point"``, ODRI Bolt) the same NLP holds the stance point's position only
(3 constraints, ``lambda`` a force in the friction pyramid), the guard has no flatness and the impact holds the
landing point; the base's rotation about the stance point is then left to the zero dynamics, so it is
collocated: with ``exact`` outputs (the joints the outputs' polynomial, the stance point held at every node) the
base's roll, pitch and yaw alone, the rest of the state a function of them and of the joints.

Transcription: as AMBER's (:mod:`hzd_core.planar.gait`), Hermite-Simpson in separated form
with ``N`` intervals (``2N + 1`` nodes), decision variables ``q, dq, ddq`` (18 each), ``u`` (12)
and the stance wrench ``lambda`` (force and moment at the sole centre, world axes) at every node,
the step time ``T`` and ``alpha`` (12 x 8, degree 7). At every node

* ``RNEA(q, dq, ddq) = [0; u] + J_st^T lambda`` and ``J_st ddq + dJ_st dq = 0`` (stance sole fixed),
* ``ddy + kd dy + kp y = 0`` for the outputs ``y = q_joints - b_alpha(t / T)`` (TIME phase),
* the wrench in the friction pyramid, the centre of pressure inside the sole (with a margin),
  a bounded torsional moment; the swing sole's corners above the floor, a mid-step clearance, the
  feet apart laterally.

With 12 actuators and 18 - 6 constrained coordinates the stance phase is fully actuated: the
outputs fix the joints and the stance constraint fixes the floating base -- the "partial" HZD of
the paper. ``y = dy = 0`` at the first node puts the orbit on the output surface.

Impact and periodicity (no matrix inverse): the guard is the swing sole at height 0 AND flat
(its roll, pitch and yaw zero) at the last node, crossed downward; the reset is
``q+ = R q- + shift(q-)`` (the translation that puts the new stance sole where the old one was)
and ``dq+ = R dq_plus`` with ``M (dq_plus - dq-) = J_sw^T Lambda``, ``J_sw dq_plus = 0``; the
impulse is in the friction pyramid with its centre of pressure in the sole, the old stance foot
lifts off. Periodicity ``x_0 = Delta(x_N)`` is imposed on all 36 coordinates; the translation
in ``shift`` is what makes it hold "up to the forward/lateral position".

Saltation: ``J_Delta`` uses the exact impact Jacobian ``X = d(dq+, Lambda)/dx-``, which
``K(q-) X = -dG/dx-`` defines (implicit-function theorem), ``F-`` / ``F+`` are the trajectory's own
``(dq, ddq)`` at the last / first node. ``S_e`` is a function of the 96 variables it depends on (the
last node's ``q, dq, ddq``, the first node's ``dq, ddq``, the impulse) with ``X`` solved inside it, and
the Schatten-2p surrogate of ``sigma_max^2`` is minimised; its exact Hessian (dense over those 96) is
evaluated numerically by :class:`hzd_core.flat_foot.surrogate.SaltationSurrogateHessian` with
:class:`~hzd_core.flat_foot.surrogate.ImplicitSaltation`. Lifted as 864
variables with 864 constraints (as AMBER's is), ``X`` made ``S_e`` depend on ~740 variables, MUMPS
factorised a dense front of ~1140 rows twice an iteration (0.17 s) and a paper-weight gait took 30-44 s;
solved inside, the factorisations take 25 ms an iteration, a paper-weight process 6-16 s from the gait
library, and from the same start IPOPT reaches the same optimum. :func:`flat_foot_gait_metrics`
reports the true ``sigma_max`` with ``J_Delta`` obtained independently, by AD of the reset map.

Building: as AMBER's, from small SX pieces (:mod:`hzd_core.trajopt.assembly`) -- a node, a
node's outputs, an interval, the step's ends -- whose Jacobians and Lagrangian Hessians are derived on the
piece and scattered into the NLP's: the same rows in the same order and the same derivatives as the flat
formulation (checked to round-off); the torque-only NLP in ~1.2 s, the full one in ~4.5 s, of which ~3 s
are the surrogate's derivatives (the impact's residual Jacobian differentiated twice: third derivatives of
the mass matrix). Not cached on disk: the model, so every Function, depends on the wearer.

Solving: IPOPT, exact Hessian, MUMPS; from the nearest gait of the shipped library
(:mod:`hzd_core.atalante.library`), else a continuation: the torque-only gait (1, 0) from a
kinematic stepping guess, then, for weightings with w2 / w1 above BALANCED_RATIO, the balanced (1, 1e-3)
gait, then the requested weights, each warm-started from the stage before.
"""

from __future__ import annotations

import math
import threading
import time
from dataclasses import asdict
from functools import lru_cache

import casadi as ca
import numpy as np

from hzd_core.bezier import bezier_derivatives
from hzd_core.flat_foot.model import FlatFootModel, standing_posture
from hzd_core.flat_foot.surrogate import ImplicitSaltation, SaltationSurrogateHessian, schatten_value
from hzd_core.flat_foot.symbolic import AtalanteSymbolic
from hzd_core.impact import Guard, ImpactEvent, PlasticImpact, ResetMap, lifted_saltation_top
from hzd_core.plan_result import IMPOSED_OUTPUTS, OUTPUT_CONSTRAINTS, common_metrics
from hzd_core.saltation import SaltationTerms, largest_singular_value, schatten_norm
from hzd_core.trajopt.assembly import NOT_A_CONSTRAINT, ConstraintRows, PieceAssembly, add_collocation_intervals, split
from hzd_core.trajopt.layout import VariableLayout
from hzd_core.trajopt.planner_steps import orbit_gait
from hzd_core.trajopt.solve import GaitNlp, GaitSolution, IterationReporter, gait_solution, run_ipopt

DEGREE = 7
DEFAULT_INTERVALS = 5                 # 11 nodes
DEFAULT_GAINS = (100.0, 20.0)         # (kp, kd) of ddy + kd dy + kp y = 0
# trace((S_e^T S_e)^p)^(1/p), the squared Schatten-2p norm (Schatten-16). p = 4 took 30 % fewer IPOPT
# iterations (299 vs 403 for the empty exoskeleton's (1e-6, 1e6) gait, sigma_max 2.659 vs 2.625), but
# its (1, 1e-3) gait (sigma_max 7.06) walked 10 steps through the driver at only 2 of 6 gain pairs
# (kp 1000-6000), where p = 8's walks at all of them (src/atalante_driver/test/test_walk.py)
SCHATTEN_P = 8
TORQUE_REFERENCE = 50.0               # N m: torque unit of the normalised torque cost
DEFAULT_STEP_LENGTH = 0.20            # m, slow exoskeleton walking (published crutch-less gaits)
DEFAULT_STEP_DURATION = 0.8           # s
STEP_TIME_RANGE = (0.5, 1.2)          # s   ASSUMPTION: slow walking
SPEED_RANGE = (0.05, 0.40)            # m/s ASSUMPTION
STEP_LENGTH_RANGE = (0.05, 0.35)      # m   ASSUMPTION: within the legs' reach at a bent-knee height
MIN_IMPACT_SPEED = 0.05               # m/s: the swing sole lands at least this fast (transversal guard)
SWING_CLEARANCE = 0.04                # m: swing sole centre height at mid-step (ASSUMPTION)
MIN_FOOT_SEPARATION = 0.20            # m: sole centres apart laterally (soles are 0.16 m wide)
COP_MARGIN = 0.8                      # the centre of pressure stays in this fraction of the sole
TORSION_COEFFICIENT = 0.05            # m: |n_z| <= this * f_z (ASSUMPTION)
MIN_NORMAL_FORCE_FRACTION = 0.1       # of the weight, on the stance sole
BASE_BOUNDS = {"z": (0.6, 1.1), "roll": (-0.3, 0.3), "pitch": (-0.3, 0.3), "yaw": (-0.3, 0.3)}
STANCE, SWING = "right_sole", "left_sole"
BASE_ROTATION = (3, 4, 5)             # roll, pitch, yaw in q: what a point foot leaves to the zero dynamics
WIDE = 1e3
NEIGHBOUR_BOUND_PUSH = 1e-3           # IPOPT's warm-start bound pushes from a gait library entry (see __init__)
BALANCED_RATIO = 1e-3                 # w2 / w1 of the balanced gait, the cold path's middle stage above it
# How the NLP holds the outputs y = q_joints - b_alpha(t / T) at the nodes (plan_result.OUTPUT_CONSTRAINTS):
# "dynamics", ddy + kd dy + kp y = 0 from y = dy = 0 at the first node, so y drifts by the transcription's error
# (the exoskeleton's shipped gaits: up to 5.8e-2 rad at 11 nodes); "position", y = 0 at every node (dy = ddy = 0
# at the first), so the Bezier outputs the controller tracks pass through every node of the verified orbit (but
# their velocities need not: 1.9 rad/s off the nodes' before the impact on an 11-node exoskeleton gait); "exact",
# y = dy = ddy = 0 at every node: the joints ARE the polynomial (its value, velocity and acceleration at each node)
# and the stance sole's pose and velocity are held at every node, which makes the floating base a function of the
# joints: no collocation at all, and the orbit verified at the nodes is the one the controller's reference
# describes, velocities included
# The exoskeleton's bounds by name; a robot file's robot gives its own (its parameter file's
# ``optimization_bounds``, hzd_core.flat_foot.robot_file.default_bounds)
EXOSKELETON_BOUNDS = {
    "step_time": STEP_TIME_RANGE, "speed": SPEED_RANGE, "step_length": STEP_LENGTH_RANGE,
    "default_step_length": DEFAULT_STEP_LENGTH, "default_step_duration": DEFAULT_STEP_DURATION,
    "swing_clearance": SWING_CLEARANCE, "min_foot_separation": MIN_FOOT_SEPARATION, "base_height": BASE_BOUNDS["z"],
    "base_tilt": BASE_BOUNDS["roll"][1], "min_impact_speed": MIN_IMPACT_SPEED, "cop_margin": COP_MARGIN,
    "torsion_coefficient": TORSION_COEFFICIENT, "min_normal_force_fraction": MIN_NORMAL_FORCE_FRACTION,
    "torque_reference": TORQUE_REFERENCE, "max_impact_speed": WIDE, "max_landing_slide": WIDE,
    "min_lift_off_speed": 0.0, "swing_arc": 0.0}


def gait_bounds(model: FlatFootModel) -> dict:
    """The NLP's bounds for ``model``: its parameter file's ``optimization_bounds`` over the exoskeleton's."""
    return {**EXOSKELETON_BOUNDS, **(model.parameters.get("optimization_bounds") or {})}




def _basis(tau: float, degree: int = DEGREE) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Bernstein basis values and their first two tau-derivatives (alpha @ basis = output)."""
    values = bezier_derivatives(np.eye(degree + 1), tau, 2)
    return tuple(np.asarray(v, dtype=float) for v in values)


class FlatFootKinematics:
    """The SX functions the NLP and its checks share (one model, built once)."""

    def __init__(self, model: FlatFootModel):
        self.model = model
        self.sym = AtalanteSymbolic(model)
        n = self.n = model.nq
        self.relabel = np.array(model.relabel)
        q, dq = ca.SX.sym("q", n), ca.SX.sym("dq", n)
        positions = self.sym.frame_position(q)
        self.sole_position = {name: ca.Function(f"p_{name}", [q], [positions[:, self.sym.frame_index(name)]])
                              for name in self.sym.frame_names}
        # a flat sole holds its pose (6 rows: linear, then angular velocity), a point foot its position (3)
        self.point_foot = model.foot == "point"
        self.contact_size = 3 if self.point_foot else 6
        self.jacobian = {foot: self._contact_jacobian(foot, q) for foot in (STANCE, SWING)}
        # the points of the swing foot kept above the floor between the ends of the step
        self.clearance_frames = ((SWING,) if self.point_foot else
                                 tuple(f"{SWING}_{corner}" for corner in ("front_left", "front_right", "back_left",
                                                                           "back_right")))
        self.drift = {foot: ca.Function(f"drift_{foot}", [q, dq],
                                        [ca.jtimes(self.jacobian[foot](q) @ dq, q, dq)]) for foot in (STANCE, SWING)}
        self.rotation = {foot: self.sym.frame_rotation(foot) for foot in (STANCE, SWING)}
        self.stance_reference = self._stance_reference()
        # reset of positions: mirror, then translate the new stance sole onto the reference point
        swing = self.sole_position[SWING](q)
        shift = ca.SX.zeros(n)
        shift[0] = self.stance_reference[0] - swing[0]
        shift[1] = self.stance_reference[1] + swing[1]
        self.position_reset = ca.Function("position_reset", [q], [ca.DM(self.relabel) @ q + shift])
        # the flat-foot impact of the swing sole (before relabelling): residual, KKT matrix, explicit solution
        self.impact = PlasticImpact(self.sym.mass_matrix, self.jacobian[SWING], name="flat_foot_impact")

    def _contact_jacobian(self, foot: str, q) -> ca.Function:
        jacobian = self.sym.sole_jacobian(foot)
        if not self.point_foot:
            return jacobian
        return ca.Function(f"point_jacobian_{foot}", [q], [jacobian(q)[:3, :]])

    def _stance_reference(self) -> np.ndarray:
        """Where the stance sole centre sits: the standing posture's right sole (x shifted to 0)."""
        q = standing_posture(self.model)
        point = np.array(self.sole_position[STANCE](q)).ravel()
        return np.array([0.0, point[1], 0.0])

    def stance_error(self, q):
        """The stance sole's pose error from where it stands (its position from the reference point; its rotation
        from the identity, as the small-angle rotation vector whose rate is the sole's angular velocity)."""
        position = self.sole_position[STANCE](q) - ca.DM(self.stance_reference)
        if self.point_foot:
            return position
        rotation = self.rotation[STANCE](q)
        return ca.vertcat(position, rotation[2, 1], -rotation[2, 0], rotation[1, 0])

    @staticmethod
    def flatness(rotation):
        """(roll, pitch, yaw)-like residuals of a sole rotation: zero iff it is the identity (near it)."""
        return ca.vertcat(rotation[2, 1], rotation[2, 0], rotation[1, 0])


class FlatFootGaitProblem(GaitNlp):
    """The 3D gait NLP, built once per (model, intervals, p, gains); solve it for any weights/targets."""

    def __init__(self, model: FlatFootModel, *, num_intervals: int = DEFAULT_INTERVALS, schatten_p: int = SCHATTEN_P,
                 gains=DEFAULT_GAINS, with_saltation: bool = True, torque_factory=None, stance_gains=None,
                 output_constraint: str | None = None):
        """``output_constraint``: how the outputs are held at the nodes (``OUTPUT_CONSTRAINTS``); None: as the
        model's ``optimization_bounds`` say (default ``dynamics``). ``torque_factory``: a callable giving the
        torque-only NLP of the same model and size (a cached one),
        built when the cold continuation first needs it; None: built here then. ``stance_gains`` ``(kp, kd)``: the
        stance sole's acceleration row becomes ``a + kd v + kp e = 0`` (``e`` its pose error from where it stands,
        ``v`` its velocity), which holds the sole at the position level against the transcription's drift; None:
        ``a = 0`` (an option for experiments: a robot file does not set it; a ``torque_factory`` builds its own
        NLP, so give it the same gains)."""
        if schatten_p < 1:
            raise ValueError(f"schatten_p must be a positive integer, got {schatten_p}")
        start = time.perf_counter()
        self.model = model
        self.bounds = gait_bounds(model)
        self.with_saltation = bool(with_saltation)
        self._torque_problem = None
        self._torque_factory = torque_factory
        self.kin = FlatFootKinematics(model)
        self.num_intervals = int(num_intervals)
        self.num_nodes = 2 * self.num_intervals + 1
        self.schatten_p = int(schatten_p)
        self.kp, self.kd = (float(g) for g in gains)
        self.output_constraint = str(output_constraint or self.bounds.get("output_constraint", "dynamics"))
        self._dynamics_problem = None
        if self.output_constraint not in OUTPUT_CONSTRAINTS:
            raise ValueError(f"output_constraint must be one of {OUTPUT_CONSTRAINTS}, got {self.output_constraint!r}")
        self.stance_gains = None if stance_gains is None else tuple(float(g) for g in stance_gains)
        self._build()
        self._lock = threading.Lock()
        self._reporter = IterationReporter(self.layout.size, self.lbg.size, 3, self.lbg, self.ubg)
        ipopt = {"print_level": 0, "sb": "yes", "linear_solver": "mumps", "tol": 1e-8, "constr_viol_tol": 1e-9,
                 "max_iter": 3000, "mu_strategy": "adaptive",
                 "hessian_approximation": "exact",
                 # METIS (5) orders the KKT matrix with its dense ~730 saltation block twice as well as
                 # AMD (0: 0.22 s against 0.5 s an iteration); AMD stays for the torque-only NLP
                 "mumps_pivot_order": 5 if with_saltation else 0}
        if not self.with_saltation:
            # the torque cost is O(0.1) and every row is in SI units: IPOPT's gradient scaling only
            # slowed it down (223 iterations against 62 from the stepping guess)
            ipopt["nlp_scaling_method"] = "none"
        # No lam_p and no nlp_grad (nothing reads the parameters' multipliers; the derivatives are given),
        # and the NLP as a Function: nlpsol's set-up 1.7 s -> 0.3 s a solver
        common = {"iteration_callback": self._reporter, "print_time": False, "calc_lam_p": False,
                  "no_nlp_grad": True, **self._derivatives}
        nlp_function = self.nlp_function
        self.solver = ca.nlpsol("flat_foot_gait", "ipopt", nlp_function, {**common, "ipopt": ipopt})
        warm = {**ipopt, "warm_start_init_point": "yes", "mu_init": 1e-3, "warm_start_bound_push": 1e-6,
                "warm_start_mult_bound_push": 1e-6}
        self.warm_solver = ca.nlpsol("atalante_gait_warm", "ipopt", nlp_function, {**common, "ipopt": warm})
        # From a neighbouring problem's solution (a gait library entry: another wearer or weighting) the
        # start is pushed further inside the bounds: 87 / 19 / 115 / 7 iterations against 103 / 23 / 121 / 7
        # (1.83 m 95 kg (1e-6, 1e6) / (1, 1e-3), 1.58 m 55 kg (1e-6, 1e6), the empty exoskeleton's entry),
        # the same optima. Built when first used (the continuation keeps warm_solver).
        self._neighbour_options = {**common, "ipopt": {**warm, "warm_start_bound_push": NEIGHBOUR_BOUND_PUSH,
                                                       "warm_start_mult_bound_push": NEIGHBOUR_BOUND_PUSH}}
        self._neighbour_solver = None
        self.build_time = time.perf_counter() - start

    # ------------------------------------------------------------------ build
    def _variable_layout(self) -> VariableLayout:
        n, K, c = self.kin.n, self.num_nodes, self.kin.contact_size
        m = n - 6
        layout = VariableLayout()
        for name, rows in (("q", n), ("dq", n), ("ddq", n), ("u", m), ("lambda", c)):
            layout.add(name, rows, K)
        layout.add("T", 1)
        layout.add("alpha", m, DEGREE + 1)
        layout.add("impulse", c)
        return layout

    def _build(self):
        """The NLP from small pieces (:mod:`hzd_core.trajopt.assembly`): nodes, node outputs, intervals, the
        step's ends; the same rows in the same order as the flat formulation, derivatives taken per piece."""
        kin, n, K, N = self.kin, self.kin.n, self.num_nodes, self.num_intervals
        m = n - 6
        layout = self.layout = self._variable_layout()
        index = {name: layout.indices(name) for name in layout.names()}
        x, parameters = ca.MX.sym("x", layout.size), ca.MX.sym("p", 3)        # p = (w1, w2, kappa)
        w1, w2, kappa = parameters[0], parameters[1], parameters[2]
        rows = ConstraintRows()
        assembly = PieceAssembly(x, parameters)
        alpha_columns = index["alpha"].ravel(order="F")

        # every node: dynamics, stance, [outputs: own piece], wrench, foot separation, swing corners, clearance
        node_rows, output_rows = [], []
        bounds = self.bounds
        minimum_normal = bounds["min_normal_force_fraction"] * self.model.total_mass * self.model.gravity
        exact = self.output_constraint == "exact"
        c, cone, clearance = kin.contact_size, self._cone_size(), len(kin.clearance_frames)
        for k in range(K):
            block = [rows.add("dynamics", n), rows.add("stance_acceleration", c)]
            if exact:       # the first node's stance pose and velocity: the reset's and the impact's rows
                block += [rows.add("stance_pose", c) if k > 0 else np.full(c, NOT_A_CONSTRAINT),
                          rows.add("stance_velocity", c) if k > 0 else np.full(c, NOT_A_CONSTRAINT)]
            output_rows.append(self._output_rows(rows, k))
            block += [rows.add("wrench_normal", 1, minimum_normal, ca.inf),
                      rows.add("wrench_cone", cone, -ca.inf, 0.0),
                      rows.add("foot_separation", 1, bounds["min_foot_separation"], ca.inf)]
            # the swing sole off the floor at every interior node, by swing_arc sin(pi tau) where that is set: a
            # bound of zero lets the optimum graze the floor just after lift-off, which a simulated foot scuffs
            lowest = bounds["swing_arc"] * math.sin(math.pi * k / (K - 1))
            block.append(rows.add("swing_corners", clearance, lowest, ca.inf) if 0 < k < K - 1
                         else np.full(clearance, NOT_A_CONSTRAINT))
            block.append(rows.add("swing_clearance", 1, bounds["swing_clearance"], ca.inf) if k == K // 2
                         else np.full(1, NOT_A_CONSTRAINT))
            node_rows.append(np.concatenate(block))
        node_columns = [np.concatenate([index[name][:, k] for name in ("q", "dq", "ddq", "u", "lambda")])
                        for k in range(K)]
        # (no common subexpression elimination: on the exoskeleton's node it took 1.8 s and saved 13 % of the
        # instructions)
        assembly.add("node", self._node_piece(), columns=node_columns, rows=node_rows, cse=False)
        # the outputs' basis depends on the node's time: one (small, linear in alpha) piece per node
        for k in range(K):
            columns = np.concatenate([index[name][6:, k] for name in ("q", "dq", "ddq")] + [alpha_columns, index["T"]])
            assembly.add(f"outputs_{k}", self._output_piece(k), columns=[columns], rows=[output_rows[k]])

        # every interval: Hermite-Simpson collocation and midpoint interpolation of q and dq; when the joints are the
        # outputs' polynomial, the stance pose fixes the floating base at every node on a flat sole (nothing is
        # collocated) and its position on a point foot, whose rotation about the point is collocated alone
        if not exact:
            add_collocation_intervals(assembly, rows, index, n=n, intervals=N)
        elif kin.point_foot:
            add_collocation_intervals(assembly, rows, index, n=n, intervals=N, coordinates=BASE_ROTATION)

        # the step's ends: outputs at the start, guard, reset and periodicity, impulse, step, impact Jacobian
        boundary, boundary_groups = self._boundary_piece()
        boundary_rows = np.concatenate([rows.add(group, size, lower, upper)
                                        for group, size, lower, upper in boundary_groups])
        boundary_columns = np.concatenate(
            [index["q"][:, 0], index["dq"][:, 0], index["q"][:, K - 1], index["dq"][:, K - 1], index["T"],
             alpha_columns, index["impulse"]])
        assembly.add("boundary", boundary, columns=[boundary_columns], rows=[boundary_rows])

        weights = np.full(K, 2.0)
        weights[1::2] = 4.0
        weights[0] = weights[-1] = 1.0
        weights /= 6.0 * N                                    # Simpson: (1/T) int dt
        u_index = index["u"].ravel(order="F")
        U = ca.reshape(x[u_index.tolist()], m, K)
        torque_reference = float(bounds["torque_reference"])
        torque_cost = ca.mtimes(ca.sum1(U**2), ca.DM(weights)) / (m * torque_reference**2)
        lam_f, lam_g = ca.MX.sym("lam_f"), ca.MX.sym("lam_g", rows.size)
        curvature = np.repeat(2.0 * weights / (m * torque_reference**2), m)      # d2 cost / du2, column-major U
        order = np.argsort(u_index)
        torque_hessian = ca.MX(ca.Sparsity.triplet(layout.size, layout.size, u_index[order].tolist(),
                                                   u_index[order].tolist()), lam_f * w1 * ca.DM(curvature[order]))
        hessian = assembly.hessian(lam_g) + torque_hessian
        surrogate_squared = ca.MX(0)
        if self.with_saltation:
            salt_syms = [ca.SX.sym(name, n) for name in ("qN", "dqN", "ddqN", "dq0", "ddq0")]
            sensitivity = ca.SX.sym("sensitivity", n + kin.contact_size, 2 * n)
            S_top = self._saltation(*salt_syms, sensitivity)
            self.saltation_top_fn = ca.Function("saltation_top", [*salt_syms, sensitivity], [S_top])
            # S_top as a function of the decision entries it depends on, w = x[salt_index] (sorted), through the
            # impact Jacobian X that K(q-) X = -dG/dx- defines, solved inside (not lifted as 864 variables with
            # 864 constraints: the KKT matrix's dense block is over these 96 entries instead
            # of ~740, and its factorisation 25 ms instead of 170 ms an iteration)
            natural = np.concatenate([index["q"][:, K - 1], index["dq"][:, K - 1], index["ddq"][:, K - 1],
                                      index["dq"][:, 0], index["ddq"][:, 0], index["impulse"]])
            salt_index = np.sort(natural)
            implicit = self._implicit_saltation(natural, salt_index)
            self._saltation_hessian = SaltationSurrogateHessian(layout.size, salt_index, implicit, S_top.shape,
                                                                self.schatten_p)
            # the objective's S_top(w) (its value and gradient): MX, the 24 x 24 solve one node
            w = ca.MX.sym("w", salt_index.size)
            kkt, rhs, saltation = implicit.functions
            saltation_of_w = ca.Function("saltation_of_w", [w], [saltation(w, -ca.solve(kkt(w), rhs(w)))])
            s_top = ca.reshape(saltation_of_w(x[salt_index.tolist()]), *S_top.shape)
            # S_e / kappa is O(1) (kappa: ||S_e|| of the guess); kappa^2 phi(S_e / kappa) = phi(S_e)
            bottom = ca.horzcat(ca.MX.zeros(1, 2 * n), 1 / kappa)
            surrogate_squared = kappa**2 * schatten_value(s_top / kappa, bottom, self.schatten_p)
            hessian = hessian + self._saltation_hessian(x, kappa, lam_f * w2)
        objective = w1 * torque_cost + w2 * surrogate_squared

        self.constraints = rows
        self.lbg, self.ubg = rows.bounds()
        g = assembly.constraints(rows.size)
        g_with_jacobian, jacobian = assembly.constraints_and_jacobian(rows.size)
        self.nlp_function = ca.Function("nlp", [x, parameters], [objective, g], ["x", "p"], ["f", "g"])
        self._derivatives = {
            "hess_lag": ca.Function("nlp_hess_l", [x, parameters, lam_f, lam_g], [hessian],
                                    ["x", "p", "lam_f", "lam_g"], ["triu_hess_gamma_x_x"]),
            "jac_g": ca.Function("nlp_jac_g", [x, parameters], [g_with_jacobian, jacobian], ["x", "p"],
                                 ["g", "jac_g_x"]),
            "grad_f": ca.Function("nlp_grad_f", [x, parameters], [objective, ca.gradient(objective, x)],
                                  ["x", "p"], ["f", "grad_f_x"])}
        self.torque_cost_fn = ca.Function("torque_cost", [x], [torque_cost])
        self.surrogate_fn = ca.Function("surrogate", [x, parameters], [ca.sqrt(surrogate_squared)])
        self.constraint_fn = ca.Function("constraints", [x, parameters], [g])
        qN = x[index["q"][:, K - 1].tolist()]
        self.step_length_fn = ca.Function("step_length", [x], [kin.sole_position[SWING](qN)[0]
                                                               - kin.sole_position[STANCE](qN)[0]])
        self._box_bounds()

    def _node_piece(self) -> ca.Function:
        """One node: w = (q, dq, ddq, u, lambda) -> dynamics, stance, wrench, separation, corners, clearance."""
        kin, n, c = self.kin, self.kin.n, self.kin.contact_size
        w, parameters = ca.SX.sym("w", 3 * n + (n - 6) + c), ca.SX.sym("p", 3)
        q, dq, ddq, u, lam = split(w, [n, n, n, n - 6, c])
        J = kin.jacobian[STANCE](q)
        normal, cone = self._wrench_rows(lam)
        swing, stance = kin.sole_position[SWING](q), kin.sole_position[STANCE](q)
        corners = [kin.sole_position[frame](q)[2] for frame in kin.clearance_frames]
        stance_acceleration = J @ ddq + kin.drift[STANCE](q, dq)
        if self.stance_gains is not None:
            kp, kd = self.stance_gains
            stance_acceleration = stance_acceleration + kd * (J @ dq) + kp * kin.stance_error(q)
        holonomic = [kin.stance_error(q), J @ dq] if self.output_constraint == "exact" else []
        constraints = ca.vertcat(kin.sym.rnea(q, dq, ddq) - (ca.vertcat(ca.SX.zeros(6), u) + J.T @ lam),
                                 stance_acceleration, *holonomic, normal, cone, swing[1] - stance[1],
                                 *corners, swing[2])
        return ca.Function("node_constraints", [w, parameters], [constraints])

    def _output_rows(self, rows: ConstraintRows, k: int):
        """Node k's output rows (:meth:`_output_piece`'s, by ``output_constraint``)."""
        m = self.kin.n - 6
        if self.output_constraint == "dynamics":
            return rows.add("output_dynamics", m)
        if self.output_constraint == "exact":
            return rows.add("output_exact", 3 * m)
        return rows.add("output_position", 2 * m if k == 0 else m)

    def _output_piece(self, k: int) -> ca.Function:
        """Node k's outputs: w = (q, dq, ddq of the joints, vec(alpha), T) -> ``ddy + kd dy + kp y`` (the output
        dynamics), or ``y`` (the outputs imposed; and ``ddy`` at the first node, which with ``dy = 0`` there fixes
        the joints' velocities and accelerations that the collocation leaves to the first node), or ``(y, dy, ddy)``
        (the joints are the polynomial)."""
        m = self.kin.n - 6
        w, parameters = ca.SX.sym("w", 3 * m + m * (DEGREE + 1) + 1), ca.SX.sym("p", 3)
        qa, dqa, ddqa, alpha, T = split(w, [m, m, m, m * (DEGREE + 1), 1])
        alpha = ca.reshape(alpha, m, DEGREE + 1)
        b0, b1, b2 = _basis(k / (self.num_nodes - 1))
        y, dy, ddy = qa - alpha @ b0, dqa - alpha @ b1 / T, ddqa - alpha @ b2 / T**2
        if self.output_constraint == "exact":
            rows = ca.vertcat(y, dy, ddy)
        elif self.output_constraint == "position":
            rows = ca.vertcat(y, ddy) if k == 0 else y
        else:
            rows = ddy + self.kd * dy + self.kp * y
        return ca.Function(f"output_constraints_{k}", [w, parameters], [rows])

    def _boundary_piece(self) -> tuple[ca.Function, list]:
        """The step's ends -> (Function, [(group, size, lower, upper)] in output order)."""
        kin, n = self.kin, self.kin.n
        m = n - 6
        sizes = [n, n, n, n, 1, m * (DEGREE + 1), kin.contact_size]
        w, parameters = ca.SX.sym("w", int(sum(sizes))), ca.SX.sym("p", 3)
        pieces = split(w, sizes)
        q0, dq0, qN, dqN, T, alpha, impulse = pieces
        alpha = ca.reshape(alpha, m, DEGREE + 1)
        groups, outputs = [], []

        def add(group, expression, lower=0.0, upper=None):
            expression = ca.vec(ca.SX(expression))
            groups.append((group, expression.shape[0], lower, upper))
            outputs.append(expression)

        b0, b1, _ = _basis(0.0)
        start = dq0[6:] - alpha @ b1 / T                   # y = 0 there is every node's output row when imposed
        if self.output_constraint == "dynamics":
            add("zero_dynamics_start", ca.vertcat(q0[6:] - alpha @ b0, start))
        elif self.output_constraint == "position":
            add("zero_dynamics_start", start)              # (exact: the first node's output rows hold both)
        # guard: the swing sole lands flat, moving down
        add("guard", kin.sole_position[SWING](qN)[2])
        if not kin.point_foot:
            add("guard_flat", kin.flatness(kin.rotation[SWING](qN)))
        landing = kin.jacobian[SWING](qN)[:3, :] @ dqN
        add("guard_crossing", landing[2], -self.bounds["max_impact_speed"], -self.bounds["min_impact_speed"])
        if self.bounds["max_landing_slide"] < WIDE:          # the foot set down, not swung into the floor
            slide = self.bounds["max_landing_slide"]
            add("landing_slide", landing[:2], -slide, slide)
        # reset and periodicity x_0 = Delta(x_N), without an inverse
        add("periodicity_q", q0 - kin.position_reset(qN))
        residual, _ = kin.impact.residual(qN, dqN, ca.DM(kin.relabel) @ dq0, impulse)
        add("periodicity_dq", residual)
        normal, cone = self._wrench_rows(impulse)
        add("impulse_normal", normal, 0.0, ca.inf)
        add("impulse_cone", cone, -ca.inf, 0.0)
        add("lift_off", (kin.jacobian[SWING](q0) @ dq0)[2], self.bounds["min_lift_off_speed"], ca.inf)
        step_length = kin.sole_position[SWING](qN)[0] - kin.sole_position[STANCE](qN)[0]
        add("step_length", step_length, *self.bounds["step_length"])
        add("mean_speed", step_length / T, *self.bounds["speed"])
        return ca.Function("boundary_constraints", [w, parameters], [ca.vertcat(*outputs)]), groups

    def _cone_size(self) -> int:
        """The rows of :meth:`_wrench_rows`' cone: the friction pyramid's 4 (a point foot), and a sole's centre of
        pressure and torsion 6 more."""
        return 4 if self.kin.point_foot else 10

    def _wrench_rows(self, wrench):
        """(normal force, the friction pyramid / centre of pressure / torsion rows, each <= 0) of a wrench
        (force, moment at the sole centre; a point foot's force only)."""
        mu = float(self.model.parameters["contact"]["friction_coefficient"])
        if self.kin.point_foot:
            fx, fy, fz = (wrench[i] for i in range(3))
            return fz, ca.vertcat(fx - mu * fz, -fx - mu * fz, fy - mu * fz, -fy - mu * fz)
        margin = self.bounds["cop_margin"]
        half_length = margin * self.model.sole["length"] / 2
        half_width = margin * self.model.sole["width"] / 2
        fx, fy, fz, nx, ny, nz = (wrench[i] for i in range(6))
        rows = []
        for value, bound in ((fx, mu * fz), (fy, mu * fz), (nx, half_width * fz), (ny, half_length * fz),
                             (nz, self.bounds["torsion_coefficient"] * fz)):
            rows += [value - bound, -value - bound]
        return fz, ca.vertcat(*rows)

    def _saltation(self, qN, dqN, ddqN, dq0, ddq0, sensitivity):
        """[S, S_g] (36 x 37) from the lifted impact Jacobian: S_e = [[S, S_g], [0, 1]]. The guard-crossing
        row keeps J_h^T F- (the sole's landing speed) away from zero: no grazing impact."""
        kin = self.kin
        return lifted_saltation_top(position_reset=kin.position_reset,
                                    guard_height=lambda q: kin.sole_position[SWING](q)[2], relabel=kin.relabel,
                                    q_minus=qN, F_minus=ca.vertcat(dqN, ddqN), F_plus=ca.vertcat(dq0, ddq0),
                                    impact_jacobian=sensitivity)

    def _implicit_saltation(self, natural, salt_index) -> ImplicitSaltation:
        """vec(S_top) of ``w = x[salt_index]`` (sorted) through the impact Jacobian X that ``K(q-) X = -dG/dx-``
        defines, ``natural`` the same entries as (qN, dqN, ddqN, dq0, ddq0, impulse)."""
        kin, n = self.kin, self.kin.n
        w = ca.SX.sym("w", salt_index.size)
        qN, dqN, ddqN, dq0, ddq0, impulse = ca.vertsplit(w[np.searchsorted(salt_index, natural).tolist()],
                                                         [0, n, 2 * n, 3 * n, 4 * n, 5 * n,
                                                          5 * n + kin.contact_size])
        _, residual_jacobian = kin.impact.residual(qN, dqN, ca.DM(kin.relabel) @ dq0, impulse)
        x = ca.SX.sym("X", *residual_jacobian.shape)
        kkt = ca.Function("impact_kkt_of_w", [w], [kin.impact.kkt(qN)])
        rhs = ca.Function("impact_rhs_of_w", [w], [residual_jacobian])
        saltation = ca.Function("saltation_of_w_x", [w, x], [ca.vec(self.saltation_top_fn(qN, dqN, ddqN, dq0, ddq0,
                                                                                          x))])
        return ImplicitSaltation(saltation, kkt, rhs)

    def _box_bounds(self):
        model, layout, K = self.model, self.layout, self.num_nodes
        lower, upper = np.full(layout.size, -WIDE), np.full(layout.size, WIDE)
        q_low, q_high = np.full(model.nq, -WIDE), np.full(model.nq, WIDE)
        tilt = self.bounds["base_tilt"]
        for name, (low, high) in (("z", self.bounds["base_height"]), ("roll", (-tilt, tilt)), ("pitch", (-tilt, tilt)),
                                  ("yaw", (-tilt, tilt))):
            i = model.coordinates.index(name)
            q_low[i], q_high[i] = low, high
        limits = {body.joint: body.limits for body in model.bodies if body.limits is not None}
        for i, name in enumerate(model.actuated):
            q_low[6 + i], q_high[6 + i] = limits[name]
        velocity = model.actuator_array("velocity")
        dq_low = np.concatenate([np.full(6, -WIDE), -velocity])
        dq_high = np.concatenate([np.full(6, WIDE), velocity])
        for name, low, high in (("q", q_low, q_high), ("dq", dq_low, dq_high)):
            layout.set(lower, name, np.tile(low[:, None], (1, K)))
            layout.set(upper, name, np.tile(high[:, None], (1, K)))
        torque = model.actuator_array("torque")
        layout.set(lower, "u", np.tile(-torque[:, None], (1, K)))
        layout.set(upper, "u", np.tile(torque[:, None], (1, K)))
        layout.set(lower, "T", self.bounds["step_time"][0])
        layout.set(upper, "T", self.bounds["step_time"][1])
        for name in ("impulse", "impact_jacobian", "lambda"):
            if name not in layout.names():
                continue
            layout.set(lower, name, -np.inf)
            layout.set(upper, name, np.inf)
        self.lbx, self.ubx = lower, upper

    # ------------------------------------------------------------------ guess
    def stepping_guess(self, *, step_length: float | None = None, step_duration: float | None = None,
                       lift: float = 0.06) -> np.ndarray:
        """The standing posture plus a sinusoidal step: planar leg IK, soles flat, base from the stance sole."""
        layout, K = self.layout, self.num_nodes
        step_length = self.bounds["default_step_length"] if step_length is None else step_length
        step_duration = self.bounds["default_step_duration"] if step_duration is None else step_duration
        tau_fine = np.linspace(0.0, 1.0, 401)
        q_fine = np.array([self._guess_configuration(tau, step_length, lift) for tau in tau_fine])
        t_fine = tau_fine * step_duration
        dq_fine = np.gradient(q_fine, t_fine, axis=0)
        ddq_fine = np.gradient(dq_fine, t_fine, axis=0)
        pick = np.rint(np.linspace(0.0, 1.0, K) * 400).astype(int)
        q, dq, ddq = q_fine[pick].T, dq_fine[pick].T, ddq_fine[pick].T
        u, lam = np.zeros((self.model.nq - 6, K)), np.zeros((self.kin.contact_size, K))
        for k in range(K):
            need = np.array(self.kin.sym.rnea(q[:, k], dq[:, k], ddq[:, k])).ravel()
            J = np.array(self.kin.jacobian[STANCE](q[:, k]))
            # the base is unactuated: the contact carries its forces (a point foot's in least squares)
            lam[:, k] = np.linalg.lstsq(J[:, :6].T, need[:6], rcond=None)[0]
            u[:, k] = need[6:] - J[:, 6:].T @ lam[:, k]
        flat = np.zeros(layout.size)
        for name, value in (("q", q), ("dq", dq), ("ddq", ddq), ("u", u), ("lambda", lam)):
            layout.set(flat, name, value)
        layout.set(flat, "T", step_duration)
        basis = np.array([_basis(tau)[0] for tau in tau_fine])
        layout.set(flat, "alpha", np.linalg.lstsq(basis, q_fine[:, 6:], rcond=None)[0].T)
        flat = np.clip(flat, self.lbx, self.ubx)
        self.fill_lifted(flat)
        return flat

    def _guess_configuration(self, tau, step_length, lift):
        """Pelvis moves -L/2 -> L/2 over the stance sole; the swing sole -L -> L with a sinusoidal lift."""
        model = self.model
        q = standing_posture(model)
        lengths = model.segment_lengths
        ankle_forward = model.sole["centre"][0]
        leg_height = 0.92 * (lengths["thigh"] + lengths["shank"])    # knees bent: reach for the step
        knee_sign = math.copysign(1.0, model.parameters["standing"].get("knee", 1.0))   # which way the knees bend
        pelvis = -step_length / 2 + step_length * tau
        swing = -step_length + step_length * (1 - math.cos(math.pi * tau))
        index = model.coordinates.index
        for leg, sole_x, height in (("right", 0.0, 0.0), ("left", swing, lift * math.sin(math.pi * tau))):
            hip, knee = _planar_leg_ik(sole_x - ankle_forward - pelvis, -leg_height + height,
                                       lengths["thigh"], lengths["shank"], knee_sign)
            q[index(f"{leg}_hip_sagittal")], q[index(f"{leg}_knee")] = hip, knee
            if f"{leg}_ankle_sagittal" in model.coordinates:        # the sole flat (a point foot has no ankle)
                q[index(f"{leg}_ankle_sagittal")] = -(hip + knee)
        q[:3] = 0.0
        sole = np.array(self.kin.sole_position[STANCE](q)).ravel()
        q[:3] = self.kin.stance_reference - sole
        return q

    def saltation_scale(self, flat) -> float:
        """kappa for a guess (its impulse filled): its ||S_e||_2, so S_e / kappa starts O(1)."""
        if not self.with_saltation:
            return 1.0
        callback = self._saltation_hessian
        s_top = callback.saltation.value(np.asarray(flat)[callback.index]).reshape(callback.shape, order="F")
        matrix = np.vstack([s_top, np.eye(1, s_top.shape[1], s_top.shape[1] - 1)])
        return max(largest_singular_value(matrix), 1.0)

    def _impulse(self, flat) -> np.ndarray:
        """The plastic impulse at the last node (exact when the trajectory is feasible)."""
        q, dq = self.layout.get(flat, "q"), self.layout.get(flat, "dq")
        return self.kin.impact.impulse(q[:, -1], dq[:, -1])

    def fill_lifted(self, flat) -> None:
        """Set the lifted variable (the impulse) consistently with the trajectory."""
        self.layout.set(flat, "impulse", self._impulse(flat))

    @property
    def torque_problem(self) -> FlatFootGaitProblem:
        """The same NLP without the saltation term (the same variables and constraints): the (w1, 0) stage, fast."""
        if not self.with_saltation:
            return self
        if self._torque_problem is None and self._torque_factory is not None:
            self._torque_problem = self._torque_factory()
        if self._torque_problem is None:
            self._torque_problem = FlatFootGaitProblem(self.model, num_intervals=self.num_intervals,
                                                       schatten_p=self.schatten_p, gains=(self.kp, self.kd),
                                                       stance_gains=self.stance_gains,
                                                       with_saltation=False, output_constraint=self.output_constraint)
        return self._torque_problem

    @property
    def dynamics_problem(self) -> FlatFootGaitProblem:
        """The same NLP with the outputs' dynamics at the nodes instead of the outputs (built when first used):
        where a cold solve of imposed outputs starts."""
        if self._dynamics_problem is None:
            self._dynamics_problem = FlatFootGaitProblem(
                self.model, num_intervals=self.num_intervals, schatten_p=self.schatten_p, gains=(self.kp, self.kd),
                stance_gains=self.stance_gains, with_saltation=self.with_saltation, output_constraint="dynamics")
        return self._dynamics_problem

    def lift(self, start: np.ndarray, multipliers=None, kappa=None):
        """A torque-only solution as a start of this NLP (the same variables and constraints since the impact
        Jacobian is no longer lifted): a copy with the impulse refilled, and its kappa."""
        flat = np.array(start, dtype=float)
        self.fill_lifted(flat)
        kappa = self.saltation_scale(flat) if kappa is None else kappa
        return flat, multipliers, kappa

    # ------------------------------------------------------------------ solve
    def default_targets(self, *, step_duration=None, step_length=None, speed=None):
        """Fill in the slow-walking defaults: at most two of the three are kept (they determine the third)."""
        given = sum(value is not None for value in (step_duration, step_length, speed))
        default_duration, default_length = self.bounds["default_step_duration"], self.bounds["default_step_length"]
        if given >= 2:
            return step_duration, step_length, speed
        if speed is not None:
            return step_duration or default_duration, None, speed
        return step_duration or default_duration, step_length or default_length, None

    def solve(self, *, w1: float, w2: float, guess=None, step_duration=None, step_length=None, speed=None,
              time_limit: float = 120.0, progress=None, multipliers=None,
              from_neighbour: bool = False) -> GaitSolution:
        """Solve for (w1, w2) and the targets (defaults: 0.2 m steps of 0.8 s).

        Without a ``guess``: the torque-only gait (1, 0) from :meth:`stepping_guess`, then the
        requested weights warm-started from it (primal and dual), as for AMBER. The weights are
        divided by the larger-priority one (w2 if positive, else w1) before IPOPT sees them -- the
        optimum depends on their ratio only, and the paper's (1e-6, 1e6) would otherwise hand
        IPOPT an objective of 1e9 or of 1e-7; ``objective`` is reported in the caller's weights.
        ``multipliers`` ``(lam_x, lam_g)`` with a ``guess``: a primal-dual warm start; ``from_neighbour``: the
        guess solves a neighbouring problem (a gait library's entry), so the start is pushed further inside.
        """
        scale = w2 if w2 > 0 else w1
        if not scale > 0:
            raise ValueError(f"need w1 > 0 or w2 > 0, got ({w1}, {w2})")
        step_duration, step_length, speed = self.default_targets(
            step_duration=step_duration, step_length=step_length, speed=speed)
        with self._lock:
            solution = self._solve(w1 / scale, w2 / scale, guess, step_duration, step_length, speed, time_limit,
                                   progress, multipliers, from_neighbour)
        solution.objective *= scale
        return solution

    def _solve(self, w1, w2, guess, step_duration, step_length, speed, time_limit, progress, multipliers=None,
               from_neighbour=False):
        bounds = self.bounds_for(step_duration=step_duration, step_length=step_length, speed=speed)
        if guess is not None:
            return self._run(w1, w2, guess, *bounds, time_limit, progress, multipliers,
                             from_neighbour=from_neighbour)
        if self.output_constraint in IMPOSED_OUTPUTS:
            return self._through_output_dynamics(w1, w2, bounds, (step_duration, step_length, speed), time_limit,
                                                 progress)
        length = step_length if step_length is not None else speed * step_duration
        duration = step_duration if step_duration is not None else step_length / speed
        torque = self.torque_problem
        guess = torque.stepping_guess(step_length=length, step_duration=duration)
        torque_bounds = torque.bounds_for(step_duration=step_duration, step_length=step_length, speed=speed)
        if w2 == 0:
            return torque._run(w1, w2, guess, *torque_bounds, time_limit, progress)
        runs = [torque._run(1.0, 0.0, guess, *torque_bounds, time_limit, progress)]
        first = runs[0]
        guess, multipliers, kappa = self.lift(first.variables if first.converged else guess,
                                              first.multipliers if first.converged else None)
        from_balanced = False
        if w1 == 0 or w2 / w1 > BALANCED_RATIO:
            # a saltation-heavy weighting through the balanced gait: straight from the torque gait, IPOPT
            # reached worse local optima (||S_e|| 4.16 / 4.94 for the empty exoskeleton / a 1.58 m wearer at
            # (1e-6, 1e6), against 2.63 / 2.80 through (1, 1e-3), the optimum the lifted formulation reached
            # directly in 431 it)
            balanced = self._run(1.0 / BALANCED_RATIO, 1.0, guess, *bounds, self._time_left(time_limit, runs),
                                 self._shifted(progress, runs), multipliers, kappa=kappa)
            runs.append(balanced)
            if balanced.converged:      # from another problem's solution: IPOPT's start pushed inside as for a
                guess, multipliers, kappa = balanced.variables, balanced.multipliers, None     # library entry
                from_balanced = True
        final = self._run(w1, w2, guess, *bounds, self._time_left(time_limit, runs), self._shifted(progress, runs),
                          multipliers, kappa=kappa, from_neighbour=from_balanced)
        runs.append(final)
        weights = [[1.0, 0.0]] + [[1.0 / BALANCED_RATIO, 1.0]] * (len(runs) - 2) + [[float(w1), float(w2)]]
        final.stages = [{"weights": stage_weights, "status": run.status, "iterations": run.iterations,
                         "wall_time": run.wall_time} for stage_weights, run in zip(weights, runs, strict=True)]
        final.iterations = sum(run.iterations for run in runs)
        final.wall_time = sum(run.wall_time for run in runs)
        return final

    def _through_output_dynamics(self, w1, w2, bounds, targets, time_limit, progress) -> GaitSolution:
        """A cold solve of imposed outputs, from the gait whose output dynamics hold at the nodes: IPOPT took 3130 /
        3368 iterations from the stepping guess (the exoskeleton at 21 nodes, (1, 1e-3) / (1e-6, 1e6)), and 37 /
        229 from that gait after its own 169 / 401 (the same optima)."""
        first = self.dynamics_problem._solve(w1, w2, None, *targets, time_limit, progress)
        final = self._run(w1, w2, first.variables, *bounds, self._time_left(time_limit, [first]),
                          self._shifted(progress, [first]))
        earlier = first.stages or [{"weights": [float(w1), float(w2)], "status": first.status,
                                    "iterations": first.iterations, "wall_time": first.wall_time}]
        final.stages = [{**stage, "output_constraint": "dynamics"} for stage in earlier] + [
            {"weights": [float(w1), float(w2)], "status": final.status, "iterations": final.iterations,
             "wall_time": final.wall_time, "output_constraint": self.output_constraint}]
        final.iterations += first.iterations
        final.wall_time += first.wall_time
        return final

    @staticmethod
    def _time_left(time_limit: float, runs) -> float:
        return max(time_limit - sum(run.wall_time for run in runs), 1e-3)

    @staticmethod
    def _shifted(progress, runs):
        """``progress`` continued after the earlier stages (iterations and time counted on)."""
        if progress is None:
            return None
        offset, elapsed = sum(run.iterations + 1 for run in runs), sum(run.wall_time for run in runs)
        return lambda i, f, inf, seconds: progress(i + offset, f, inf, seconds + elapsed)

    def _run(self, w1, w2, guess, lbx, ubx, lbg, ubg, time_limit, progress, multipliers=None,
             kappa=None, from_neighbour=False) -> GaitSolution:
        guess = np.array(guess, dtype=float)
        self.fill_lifted(guess)
        kappa = self.saltation_scale(guess) if kappa is None else kappa
        parameters, bounds = np.array([w1, w2, kappa]), (lbx, ubx, lbg, ubg)
        warm_solver = self.warm_solver
        if from_neighbour:
            if self._neighbour_solver is None:
                self._neighbour_solver = ca.nlpsol("atalante_gait_neighbour", "ipopt", self.nlp_function,
                                                   self._neighbour_options)
            warm_solver = self._neighbour_solver
        run = run_ipopt((self.solver, warm_solver), self._reporter, guess=guess, parameters=parameters,
                        bounds=bounds, time_limit=time_limit, progress=progress, multipliers=multipliers)
        z = run.variables
        surrogate = float(self.surrogate_fn(z, parameters)) if self.with_saltation else math.nan
        return gait_solution(self.layout, run, self.num_nodes, step_length=float(self.step_length_fn(z)),
                             torque_cost=float(self.torque_cost_fn(z)), saltation_surrogate=surrogate,
                             residuals=self.residuals(z, parameters, bounds), kappa=float(kappa))


def _planar_leg_ik(dx: float, dz: float, thigh: float, shank: float, knee_sign: float = 1.0) -> tuple[float, float]:
    """(hip, knee) sagittal angles putting the ankle at (dx, dz) from the hip (hip > 0: thigh back; the knee's sign
    ``knee_sign``: positive for a knee that bends like a human's about +y)."""
    reach = math.hypot(dx, dz)
    cos_knee = (reach**2 - thigh**2 - shank**2) / (2 * thigh * shank)
    knee = knee_sign * math.acos(min(max(cos_knee, -1.0), 1.0))
    direction = math.atan2(-dx, -dz)
    return direction - math.atan2(shank * math.sin(knee), thigh + shank * math.cos(knee)), knee


# ====================================================================== independent checks
def impact_event(problem: FlatFootGaitProblem) -> ImpactEvent:
    """The guard (swing sole height), the reset map (flat-foot impact, mirror, translation) and the impact,
    with ``J_Delta`` by AD of the reset map: independent of the NLP's lifted impact Jacobian."""
    return _impact_event(problem.kin)


@lru_cache(maxsize=8)
def _impact_event(kin: FlatFootKinematics) -> ImpactEvent:
    n = kin.n
    x = ca.MX.sym("x", 2 * n)          # MX: the 24 x 24 impact solve stays one node (SX would expand it)
    q, dq = x[:n], x[n:]
    dq_plus, _ = kin.impact.post_impact(q, dq)
    x_plus = ca.vertcat(kin.position_reset(q), ca.DM(kin.relabel) @ dq_plus)
    return ImpactEvent(guard=Guard.from_expression(x, kin.sole_position[SWING](q)[2]),
                       reset=ResetMap.from_expression(x, x_plus), impact=kin.impact)


def saltation_terms(problem: FlatFootGaitProblem, solution: GaitSolution) -> SaltationTerms:
    """The saltation terms at the solution's impact, J_Delta by AD of the reset map (not the NLP's lifted block)."""
    K = problem.num_nodes
    x_minus = np.concatenate([solution.q[:, K - 1], solution.dq[:, K - 1]])
    F_minus = np.concatenate([solution.dq[:, K - 1], solution.ddq[:, K - 1]])
    F_plus = np.concatenate([solution.dq[:, 0], solution.ddq[:, 0]])
    return impact_event(problem).saltation(x_minus, F_minus, F_plus)


def flat_foot_gait_metrics(problem: FlatFootGaitProblem, solution: GaitSolution) -> dict:
    """Metrics computed independently of the NLP's lifted variables where possible."""
    K = problem.num_nodes
    x_minus = np.concatenate([solution.q[:, K - 1], solution.dq[:, K - 1]])
    x_first = np.concatenate([solution.q[:, 0], solution.dq[:, 0]])
    periodicity = float(np.abs(impact_event(problem).reset.apply(x_minus) - x_first).max())
    try:
        S_e = saltation_terms(problem, solution).S_e
        sigma = largest_singular_value(S_e)
        # None: a torque-only gait has no lifted surrogate to check
        consistency = (None if math.isnan(solution.saltation_surrogate)
                       else abs(solution.saltation_surrogate - schatten_norm(S_e, problem.schatten_p)))
    except (ValueError, np.linalg.LinAlgError):
        sigma = consistency = float("nan")
    stance = np.array([np.array(problem.kin.sole_position[STANCE](solution.q[:, k])).ravel() for k in range(K)])
    metrics = common_metrics(problem, solution, saltation_norm=sigma, consistency=consistency,
                             periodicity=periodicity, torque_reference=problem.bounds["torque_reference"])
    metrics.update(
        solver="IPOPT (MUMPS; METIS ordering with the saltation term), exact Hessian; CasADi SX + numeric "
               "surrogate Hessian",
        step_length=solution.step_length, mean_speed=solution.step_length / solution.step_duration,
        min_normal_force=float(solution.contact_force[2].min()),
        stance_sole_drift=float(np.abs(stance - stance[0]).max()))
    return metrics


def solution_to_gait(problem: FlatFootGaitProblem, solution: GaitSolution, *, weights: dict,
                     metrics: dict, targets: dict | None = None):
    """The solved orbit as a Gait (time phase, degree 7, a row per joint), in the same file format as AMBER's."""
    model = problem.model
    targets = dict(targets or {})
    if model.subject is not None:
        targets["subject"] = asdict(model.subject)
    return orbit_gait(model, solution, contact={"stance_foot": STANCE, "swing_foot": SWING,
                                                "type": model.contact_type},
                      weights=weights, phase={"type": "time"}, metrics=metrics, targets=targets)


def independent_checks(metrics: dict) -> list[str]:
    """The metrics a gait must pass besides its constraints: periodicity, and saltation consistency
    when the surrogate is in the NLP."""
    return ["periodicity_error"] + (["saltation_consistency"] if metrics["saltation_consistency"] is not None
                                    else [])


def solution_failures(problem, solution) -> list[str]:
    """Why a solve is not a gait (empty when it is): not converged, a constraint or an independent check off."""
    metrics = flat_foot_gait_metrics(problem, solution)
    failures = [] if solution.converged else [f"IPOPT did not converge: {solution.status}"]
    from hzd_core.plan_result import check_failures

    return failures + check_failures(solution, metrics, independent_checks(metrics))


