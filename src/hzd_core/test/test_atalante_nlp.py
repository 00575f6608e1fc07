"""The 3D Atalante gait NLP (partial HZD, flat-foot stance, time phase, 12 x 8 Bezier outputs).

The torque-optimal gait (w = (1, 0)) of the empty exoskeleton is solved once per module through
the planner API and checked independently of the NLP: the dynamics at every node with Pinocchio,
periodicity through the reset map (flat-foot impact + mirror relabelling, solved afresh), every
bound, the friction pyramid and the centre of pressure, the outputs on the Bezier polynomials,
the gait file round trip; the extended saltation matrix (J_Delta by AD of the reset map) is
checked to first order against the true guard and reset. Two random subjects: slow tests.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from hzd_core.atalante.model import build_model
from hzd_core.atalante.planning import subject_from_request
from hzd_core.atalante.problem import atalante_gait_problem
from hzd_core.bezier import bezier
from hzd_core.flat_foot import gait as nlp
from hzd_core.gait import Gait
from hzd_core.human import random_subjects
from hzd_core.plan_result import CHECK_TOLERANCE
from hzd_core.planning import PlanRequest, plan_gait
from hzd_core.trajopt.solve import CONVERGED_STATUSES

TOLERANCE = 1e-6


@pytest.fixture(scope="module")
def empty_result():
    result = plan_gait(PlanRequest(robot="atalante", w1=1.0, w2=0.0, time_limit=300.0))
    assert result.success, result.message
    return result


def _check_gait(gait: Gait, model):
    """Shared independent checks of a solved gait; returns the Pinocchio dynamics residual."""
    trajectory = gait.trajectory
    q, dq, ddq, u = (np.asarray(trajectory[key]) for key in ("q", "dq", "ddq", "u"))
    wrench = np.asarray(trajectory["contact_force"])
    pmodel = model.pinocchio_model()
    data = pmodel.createData()
    stance = pmodel.getFrameId("right_sole")
    worst = 0.0
    for k in range(q.shape[0]):
        tau = pin.rnea(pmodel, data, q[k], dq[k], ddq[k])
        pin.computeJointJacobians(pmodel, data, q[k])
        pin.framesForwardKinematics(pmodel, data, q[k])
        J = pin.getFrameJacobian(pmodel, data, stance, pin.LOCAL_WORLD_ALIGNED)
        generalised = np.concatenate([np.zeros(6), u[k]]) + J.T @ wrench[k]
        worst = max(worst, float(np.abs(tau - generalised).max()))
    # bounds: joints, velocities, torques (model limits)
    limits = np.array([body.limits for body in model.bodies if body.limits is not None])
    assert np.all(q[:, 6:] >= limits[:, 0] - TOLERANCE) and np.all(q[:, 6:] <= limits[:, 1] + TOLERANCE)
    assert np.all(np.abs(dq[:, 6:]) <= model.actuator_array("velocity") + TOLERANCE)
    assert np.all(np.abs(u) <= model.actuator_array("torque") + TOLERANCE)
    # unilateral contact, friction pyramid, centre of pressure inside the sole
    mu = model.parameters["contact"]["friction_coefficient"]
    fz = wrench[:, 2]
    assert np.all(fz > 0.05 * model.total_mass * model.gravity)
    assert np.all(np.abs(wrench[:, :2]) <= mu * fz[:, None] + TOLERANCE)
    cop_x, cop_y = -wrench[:, 4] / fz, wrench[:, 3] / fz
    assert np.all(np.abs(cop_x) <= model.sole["length"] / 2) and np.all(np.abs(cop_y) <= model.sole["width"] / 2)
    # outputs: the joints follow the 7th-order Bezier polynomials of the time phase
    assert gait.alpha.shape == (12, 8) and gait.phase == {"type": "time"}
    t = np.asarray(trajectory["t"])
    outputs = np.array([bezier(gait.alpha, tk / gait.step_duration) for tk in t])
    # ddy + kd dy + kp y = 0 with y = dy = 0 at the start: y is zero up to the 5-interval discretisation
    assert np.abs(outputs - q[:, 6:]).max() < 0.02
    np.testing.assert_allclose(outputs[0], q[0, 6:], atol=1e-7)     # y = 0 at the start (on the surface)
    return worst


def test_empty_gait_dynamics_bounds_and_outputs(empty_result):
    model = build_model()
    worst = _check_gait(empty_result.gait, model)
    assert worst < 1e-6, f"Pinocchio RNEA disagrees with the NLP's dynamics by {worst:.2e}"
    metrics = empty_result.metrics
    assert metrics["step_length"] == pytest.approx(nlp.DEFAULT_STEP_LENGTH, abs=1e-6)
    assert metrics["step_duration"] == pytest.approx(nlp.DEFAULT_STEP_DURATION, abs=1e-9)
    assert metrics["stance_sole_drift"] < 3e-3        # acceleration-level stance constraint between nodes


def test_empty_gait_is_periodic_through_the_flat_foot_reset(empty_result):
    """Independent impact: solve the KKT system of the plastic flat-foot impact again, relabel, compare."""
    gait = empty_result.gait
    model = build_model()
    problem = atalante_gait_problem(with_saltation=False)
    q_minus, dq_minus = np.asarray(gait.trajectory["q"][-1]), np.asarray(gait.trajectory["dq"][-1])
    dq_plus, impulse = (np.array(v).ravel() for v in problem.kin.sym.impact("left_sole")(q_minus, dq_minus))
    q_plus = np.array(problem.kin.position_reset(q_minus)).ravel()
    np.testing.assert_allclose(q_plus, gait.post_impact_q, atol=1e-7)
    np.testing.assert_allclose(model.relabel @ dq_plus, gait.post_impact_dq, atol=1e-6)
    assert impulse[2] > 0                                        # the floor pushes, it does not pull
    # the guard: the swing sole lands flat at height 0, moving down
    kin = problem.kin
    assert abs(float(kin.sole_position["left_sole"](q_minus)[2])) < 1e-7
    np.testing.assert_allclose(np.array(kin.rotation["left_sole"](q_minus)), np.eye(3), atol=1e-6)
    assert float((np.array(kin.jacobian["left_sole"](q_minus)) @ dq_minus)[2]) < -0.04
    assert empty_result.metrics["periodicity_error"] < 1e-8


def test_gait_file_round_trip(empty_result, tmp_path):
    path = empty_result.gait.save(tmp_path / "atalante.yaml")
    loaded = Gait.load(path)
    np.testing.assert_array_equal(loaded.alpha, empty_result.gait.alpha)
    assert loaded.robot == "atalante" and loaded.phase == {"type": "time"} and loaded.bezier_degree == 7
    assert loaded.contact["type"] == "flat_foot"
    for key in ("saltation_norm", "torque_cost", "status", "iterations", "wall_time"):
        assert key in loaded.metrics


def test_reported_saltation_norm_is_the_largest_singular_value(empty_result):
    problem = atalante_gait_problem(with_saltation=False)
    gait = empty_result.gait
    solution = _as_solution(gait)
    S_e = nlp.saltation_terms(problem, solution).S_e
    assert S_e.shape == (37, 37)
    sigma = np.linalg.svd(S_e, compute_uv=False)[0]
    assert gait.metrics["saltation_norm"] == pytest.approx(sigma, rel=1e-9)


def test_extended_saltation_is_first_order_accurate_in_3d(empty_result):
    """Perturb x- by eps (dx, dh); flow along F- to the shifted guard h = eps dh (true nonlinear guard:
    the swing sole height), reset with the true flat-foot impact map, flow back along F+ to the
    nominal impact time. The error of S_e [dx; dh] against that dx+ shrinks like eps^2.

    The flows are the local vector fields F- / F+ of the trajectory (its own (dq, ddq) at the last
    and first node, as the NLP uses), so this checks J_Delta, J_h and the timing terms of S_e.
    """
    problem = atalante_gait_problem(with_saltation=False)
    gait = empty_result.gait
    solution = _as_solution(gait)
    event = nlp.impact_event(problem)
    S_e = nlp.saltation_terms(problem, solution).S_e
    n = 18
    x_minus = np.concatenate([solution.q[:, -1], solution.dq[:, -1]])
    F_minus = np.concatenate([solution.dq[:, -1], solution.ddq[:, -1]])
    F_plus = np.concatenate([solution.dq[:, 0], solution.ddq[:, 0]])
    x_plus = event.reset.apply(x_minus)
    height = problem.kin.sole_position["left_sole"]

    def hit_time(x, level):
        t = 0.0
        for _ in range(30):    # Newton on h(x + F- t) = level
            value = float(height((x + F_minus * t)[:n])[2]) - level
            slope = float(np.array(event.guard.gradient(x + F_minus * t)).ravel() @ F_minus)
            t -= value / slope
        return t

    rng = np.random.default_rng(11)
    for _ in range(3):
        direction = rng.normal(size=2 * n + 1)
        direction /= np.linalg.norm(direction)
        errors = []
        for eps in (1e-3, 1e-4, 1e-5):
            dx, dh = eps * direction[:2 * n], eps * direction[2 * n]
            t = hit_time(x_minus + dx, dh)
            post = event.reset.apply(x_minus + dx + F_minus * t) - F_plus * t
            predicted = S_e @ np.concatenate([dx, [dh]])
            errors.append(np.linalg.norm(post - x_plus - predicted[:2 * n]))
        ratios = np.array(errors[:-1]) / np.array(errors[1:])
        assert np.all(ratios > 50), (errors, ratios)      # eps^2: a factor ~100 per decade


def test_invalid_atalante_requests_say_what_to_fix():
    cases = [({"step_length": 0.9}, "step_length"), ({"speed": 3.0}, "speed"),
             ({"subject": {"height": 2.5, "mass": 70.0}}, "height"), ({"subject": {"mass": 70.0}}, "missing"),
             ({"subject": {"height": 1.7, "mass": 70.0, "shoe": 1}}, "unknown"),
             ({"subject": {"height": 1.7, "mass": 70.0, "thigh_length": 0.1}}, "thigh_length")]
    for changes, words in cases:
        request = PlanRequest(robot="atalante", w1=1.0, w2=0.0, **changes)
        with pytest.raises(ValueError, match=words):
            request.validate()
    assert subject_from_request({"height": 1.75, "mass": 70.0}).thigh_length == pytest.approx(0.245 * 1.75)


@pytest.mark.slow
@pytest.mark.parametrize("index", [0, 1])
def test_subject_gaits_are_periodic_and_within_bounds(index):
    subject = random_subjects(2, seed=3)[index]
    request = PlanRequest(robot="atalante", w1=1.0, w2=0.0, time_limit=300.0,
                          subject={"height": subject.height, "mass": subject.mass,
                                   "thigh_length": subject.thigh_length, "shank_length": subject.shank_length})
    result = plan_gait(request)
    assert result.success, result.message
    model = build_model(subject)
    assert _check_gait(result.gait, model) < 1e-6
    assert result.metrics["periodicity_error"] < 1e-8
    assert result.gait.targets["subject"]["height"] == pytest.approx(subject.height)
    assert model.total_mass > build_model().total_mass + 30.0          # the wearer's mass is in the model


def _as_solution(gait: Gait):
    """The numbers of a gait in the shape the NLP's check functions take."""
    trajectory = gait.trajectory
    fields = {key: np.asarray(trajectory[key]).T for key in ("q", "dq", "ddq", "u", "contact_force")}
    return nlp.GaitSolution(
        converged=True, status="", iterations=0, wall_time=0.0, objective=0.0, variables=np.zeros(0),
        time=np.asarray(trajectory["t"]), impulse=np.zeros(6), alpha=gait.alpha, step_duration=gait.step_duration,
        step_length=gait.metrics["step_length"], torque_cost=gait.metrics["torque_cost"],
        saltation_surrogate=float("nan"), **fields)


def test_the_assembled_derivatives_are_those_of_automatic_differentiation():
    """The NLP built from pieces: its Jacobian, gradient and Lagrangian Hessian against CasADi's AD of
    the whole NLP's f and g (the torque-only NLP on 5 nodes: the surrogate's numeric Hessian has its own test)."""
    import casadi as ca

    problem = nlp.FlatFootGaitProblem(build_model(), num_intervals=2, with_saltation=False)
    x, p = ca.MX.sym("x", problem.layout.size), ca.MX.sym("p", 3)
    lam_f, lam_g = ca.MX.sym("lam_f"), ca.MX.sym("lam_g", problem.lbg.size)
    f, g = problem.nlp_function(x, p)
    automatic = ca.Function("ad", [x, p, lam_f, lam_g], [
        g, ca.jacobian(g, x), ca.gradient(f, x), ca.triu(ca.hessian(lam_f * f + ca.dot(lam_g, g), x)[0])])
    rng = np.random.default_rng(0)
    z = problem.stepping_guess() + 0.01 * rng.normal(size=problem.layout.size)
    parameters, multipliers = np.array([0.7, 1.3, 2.0]), rng.normal(size=problem.lbg.size)
    derivatives = problem._derivatives
    ours = [derivatives["jac_g"](z, parameters)[0], derivatives["jac_g"](z, parameters)[1],
            derivatives["grad_f"](z, parameters)[1], derivatives["hess_lag"](z, parameters, 0.8, multipliers)]
    for name, mine, theirs in zip(("g", "jacobian", "gradient", "hessian"), ours,
                                  automatic(z, parameters, 0.8, multipliers), strict=True):
        theirs = np.array(ca.densify(theirs))
        np.testing.assert_allclose(np.array(ca.densify(mine)), theirs, rtol=0,
                                   atol=1e-12 * max(1.0, np.abs(theirs).max()), err_msg=name)
    # the constraint groups tile the rows in order, each row once
    spans = sorted((s.start, s.stop) for spans in problem.constraints.groups.values() for s in spans)
    assert spans[0][0] == 0 and spans[-1][1] == problem.lbg.size
    assert all(a[1] == b[0] for a, b in zip(spans, spans[1:], strict=False))


def test_the_saltation_terms_hessian_is_the_derivative_of_the_objectives_gradient():
    """The full NLP's objective: its Lagrangian Hessian at lam_g = 0 (the torques' diagonal and the
    surrogate's numeric block, the impact Jacobian solved inside the saltation matrix, derivatives by the
    implicit-function theorem) against central differences of its gradient (CasADi's AD through the solve),
    over the 96 entries the saltation matrix depends on and the torques; zero elsewhere. (The constraints
    are the torque-only NLP's, checked above; CasADi's own MX Hessian through the solve takes 30 s.)"""
    import casadi as ca

    problem = nlp.FlatFootGaitProblem(build_model(), num_intervals=2, with_saltation=True)
    rng = np.random.default_rng(1)
    z = problem.stepping_guess() + 0.01 * rng.normal(size=problem.layout.size)
    problem.fill_lifted(z)
    parameters, lam_f = np.array([0.7, 1.3, 2.0]), 0.8
    index = problem._saltation_hessian.index
    assert index.size == 96
    active = np.concatenate([index, np.sort(problem.layout.indices("u").ravel())])
    derivatives = problem._derivatives

    def gradient(point):
        return np.array(derivatives["grad_f"](point, parameters)[1]).ravel()

    step = 1e-5
    differences = np.zeros((active.size, active.size))
    for j, column in enumerate(active):
        plus, minus = z.copy(), z.copy()
        plus[column] += step
        minus[column] -= step
        differences[:, j] = ((gradient(plus) - gradient(minus)) / (2 * step))[active]
    ours = np.array(ca.densify(derivatives["hess_lag"](z, parameters, lam_f, np.zeros(problem.lbg.size))))
    block = ours[np.ix_(active, active)]
    expected = lam_f * 0.5 * (differences + differences.T)
    np.testing.assert_allclose(block + np.triu(block, 1).T, expected, rtol=0, atol=1e-6 * np.abs(expected).max())
    ours[np.ix_(active, active)] = 0.0
    assert not ours.any()
    assert not np.delete(gradient(z), active).any()


@pytest.mark.slow
def test_the_cold_path_of_a_saltation_heavy_weighting_goes_through_the_balanced_gait():
    """Without a start, (0, 1) is solved torque-only -> balanced (w2 / w1 = 1e-3) -> (0, 1), each stage from the
    one before (the direct path reached worse local optima; 5 nodes, ~35 s). Each stage converged, to either
    IPOPT status: which one is the iteration path's, and the path the host's BLAS kernels'."""
    # the output dynamics' path (the exact outputs' cold path is this one, then a stage of its own)
    problem = nlp.FlatFootGaitProblem(build_model(), num_intervals=2, with_saltation=True,
                                      output_constraint="dynamics")
    heavy = problem.solve(w1=0.0, w2=1.0, time_limit=600.0)        # bounds a hang, never the solve
    assert [stage["weights"] for stage in heavy.stages] == [[1.0, 0.0], [1.0 / nlp.BALANCED_RATIO, 1.0], [0.0, 1.0]]
    assert heavy.converged and all(stage["status"] in CONVERGED_STATUSES for stage in heavy.stages), heavy.stages
    assert max(heavy.residuals.values()) <= CHECK_TOLERANCE, heavy.residuals
    # one optimum whatever the path: SkylakeX, Haswell and Prescott kernels agree on it to 13 digits
    assert heavy.objective == pytest.approx(5.9721645437, rel=1e-6)
    assert heavy.iterations == sum(stage["iterations"] for stage in heavy.stages)
