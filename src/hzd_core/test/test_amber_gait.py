"""The solved AMBER gaits: periodic through the reset, feasible, the paper's trade-off, and the
first-order (eps^2) property of the extended saltation matrix against the real closed-loop flow.

The three paper gaits are solved once per test session (about 10 s in all)."""

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from hzd_core.gait import Gait
from hzd_core.hybrid import ClosedLoopField, amber_saltation, output_derivatives, reset_map
from hzd_core.planar.model import amber_model
from hzd_core.planning import PlanRequest, plan_gait
from hzd_core.trajopt.solve import CONVERGED_STATUSES

TOL = 1e-6


@pytest.fixture(scope="session")
def gaits():
    """The paper's three weightings, each with the default strategy (continuation from the (1, 0) gait)."""
    results = {}
    results[(1, 0)] = plan_gait(PlanRequest(w1=1.0, w2=0.0))
    results[(1, 1)] = plan_gait(PlanRequest(w1=1.0, w2=1.0))
    results[(0, 1)] = plan_gait(PlanRequest(w1=0.0, w2=1.0))
    for weights, result in results.items():
        assert result.success, f"{weights}: {result.message}"
    return {weights: result.gait for weights, result in results.items()}


@pytest.fixture(scope="module")
def model():
    return amber_model()


WEIGHTS = [(1, 0), (1, 1), (0, 1)]


def node_state(gait, k):
    return np.concatenate([gait.trajectory["q"][k], gait.trajectory["dq"][k]])


@pytest.mark.parametrize("weights", WEIGHTS)
def test_gait_is_periodic_through_the_reset(gaits, model, weights):
    gait = gaits[weights]
    x_plus = reset_map(model, node_state(gait, -1))
    np.testing.assert_allclose(x_plus, node_state(gait, 0), atol=TOL, rtol=0)
    np.testing.assert_allclose(gait.post_impact_q, gait.trajectory["q"][0])
    # HZD impact invariance: the post-impact state is on the zero-dynamics surface
    (y, dy, _), _ = output_derivatives(model, gait.alpha, *gait.phase["range"], x_plus[:7], x_plus[7:])
    assert np.abs(np.array(y)).max() < TOL and np.abs(np.array(dy)).max() < TOL


@pytest.mark.parametrize("weights", WEIGHTS)
def test_gait_satisfies_dynamics_collocation_and_guard(gaits, model, weights):
    gait = gaits[weights]
    traj = gait.trajectory
    q, dq, ddq, u, lam = traj["q"], traj["dq"], traj["ddq"], traj["u"], traj["contact_force"]
    h = gait.step_duration / ((len(q) - 1) // 2)
    for a in range(0, len(q) - 1, 2):
        mid, b = a + 1, a + 2
        for pos, vel in ((q, dq), (dq, ddq)):
            np.testing.assert_allclose(pos[b] - pos[a], h / 6 * (vel[a] + 4 * vel[mid] + vel[b]), atol=TOL, rtol=0)
            np.testing.assert_allclose(pos[mid], (pos[a] + pos[b]) / 2 + h / 8 * (vel[a] - vel[b]), atol=TOL, rtol=0)
    for k in range(len(q)):
        residual = (model.mass_matrix(q[k]) @ ddq[k] + model.bias(q[k], dq[k]) - model.B @ u[k]
                    - model.stance_jacobian(q[k]).T @ lam[k])
        assert np.abs(np.array(residual)).max() < TOL
        assert np.abs(np.array(model.stance_foot(q[k]))).max() < 5e-4      # pinned (to discretisation error)
        (y, _, ddy), _ = output_derivatives(model, gait.alpha, *gait.phase["range"], q[k], dq[k], ddq[k])
        assert np.abs(np.array(y)).max() < 3e-3   # on Z to discretisation error (y = dy = 0 at node 0, ddy at all)
    # guard: the swing foot reaches the ground at the last node, moving down, and stays above it before
    assert abs(model.swing_height(q[-1])) < TOL
    assert float((model.swing_jacobian(q[-1]) @ dq[-1])[1]) < -0.01
    assert min(model.swing_height(q[k]) for k in range(1, len(q) - 1)) > -TOL
    assert gait.phase_of(q[0]) == pytest.approx(0.0, abs=1e-9)
    assert gait.phase_of(q[-1]) == pytest.approx(1.0, abs=1e-9)


@pytest.mark.parametrize("weights", WEIGHTS)
def test_gait_respects_every_bound(gaits, model, weights):
    gait = gaits[weights]
    traj = gait.trajectory
    b, lim = model.bounds, model.limits
    q, dq, u, lam = traj["q"], traj["dq"], traj["u"], traj["contact_force"]
    knees, hips = [4, 6], [3, 5]
    assert q[:, knees].min() >= b["knee"][0] - TOL and q[:, knees].max() <= b["knee"][1] + TOL
    assert np.abs(q[:, hips]).max() <= lim["position"]["q_hipR"][1] + TOL
    assert b["pitch"][0] - TOL <= q[:, 2].min() and q[:, 2].max() <= b["pitch"][1] + TOL
    assert np.abs(dq[:, 3:]).max() <= b["joint_velocity"][1] + TOL
    assert b["hip_forward_velocity"][0] - TOL <= dq[:, 0].min() and dq[:, 0].max() <= b["hip_forward_velocity"][1] + TOL
    assert np.abs(u).max() <= lim["torque"] + TOL
    assert np.abs(lam).max() <= b["stance_grf"][1] + TOL and lam[:, 1].min() >= -TOL
    assert np.all(np.abs(lam[:, 0]) <= b["friction_coefficient"] * lam[:, 1] + TOL)
    assert b["step_time"][0] - TOL <= gait.step_duration <= b["step_time"][1] + TOL


def test_tradeoff_saltation_norm_falls_and_torque_rises_with_w2(gaits):
    sigma = [gaits[w].metrics["saltation_norm"] for w in WEIGHTS]
    torque = [gaits[w].metrics["torque_cost"] for w in WEIGHTS]
    assert sigma[0] > sigma[1] > sigma[2], sigma
    assert torque[0] < torque[1] < torque[2], torque


def test_reported_saltation_norm_is_the_largest_singular_value(gaits, model):
    gait = gaits[(1, 1)]
    traj = gait.trajectory
    terms = amber_saltation(model, node_state(gait, -1),
                            F_minus=np.concatenate([traj["dq"][-1], traj["ddq"][-1]]),
                            F_plus=np.concatenate([traj["dq"][0], traj["ddq"][0]]))
    sigma = np.linalg.svd(terms.S_e, compute_uv=False)[0]
    np.testing.assert_array_equal(terms.S_e[:, 0], 0.0)   # the reset removes x-: the NLP lifts S_e without it
    assert gait.metrics["saltation_norm"] == pytest.approx(sigma, rel=1e-9)
    assert sigma <= gait.metrics["saltation_surrogate"] <= sigma * 15 ** (1 / 16)


def test_gait_file_round_trip(gaits, tmp_path):
    gait = gaits[(1, 1)]
    path = gait.save(tmp_path / "sub" / "gait.yaml")
    loaded = Gait.load(path)
    assert loaded.model_file == gait.model_file and loaded.model_file.endswith("amber3m.yaml")
    np.testing.assert_array_equal(loaded.alpha, gait.alpha)
    assert loaded.alpha.shape == (4, 6)
    for key in ("saltation_norm", "torque_cost", "status", "iterations", "wall_time"):
        assert key in loaded.metrics
    assert loaded.metrics["status"] in CONVERGED_STATUSES


# ------------------------------------------------------------------ first-order property
def _flow(field, x0, t_span, *, level=None, model=None):
    events = None
    if level is not None:
        def events(t, x):
            return model.swing_height(x[:7]) - level
        events.terminal = True
    solution = solve_ivp(lambda t, x: field(x), t_span, x0, method="DOP853", rtol=1e-12, atol=1e-12, events=events)
    assert solution.success
    if level is None:
        return solution.y[:, -1]
    assert solution.t_events[0].size == 1, "the perturbed flow did not reach the guard"
    return solution.t_events[0][0], solution.y_events[0][0]


def test_extended_saltation_is_first_order_accurate_on_amber(gaits, model):
    """Perturb x- by eps (dx, dh), flow to the shifted guard h = eps dh, reset, flow back to the
    nominal impact time; the error of S_e [dx; dh] against the simulated dx+ shrinks like eps^2."""
    gait = gaits[(1, 1)]
    kp, kd = gait.metrics["output_gains"]["kp"], gait.metrics["output_gains"]["kd"]
    field = ClosedLoopField(model, gait.alpha, gait.phase["range"], kp=kp, kd=kd)
    x_minus = node_state(gait, -1)
    # the NLP's node accelerations are this closed loop's vector field
    np.testing.assert_allclose(field(x_minus)[7:], gait.trajectory["ddq"][-1], atol=1e-5)
    terms = amber_saltation(model, x_minus, closed_loop=field)
    x_plus = reset_map(model, x_minus)
    rng = np.random.default_rng(7)
    epsilons = [1e-3, 1e-4, 1e-5]   # two decades; at 1e-2 the second-order term is already large
    for _ in range(3):
        direction = rng.normal(size=15)
        direction /= np.linalg.norm(direction)
        errors = []
        for eps in epsilons:
            dx, dh = eps * direction[:14], eps * direction[14]
            perturbed = x_minus + dx
            ahead = model.swing_height(perturbed[:7]) > dh
            t_hit, x_hit = _flow(field, perturbed, (0.0, 0.2) if ahead else (0.0, -0.2), level=dh, model=model)
            post = reset_map(model, x_hit)
            post_at_nominal_time = _flow(field, post, (t_hit, 0.0)) if t_hit != 0 else post
            predicted = terms.S_e @ np.concatenate([dx, [dh]])
            errors.append(np.linalg.norm(post_at_nominal_time - x_plus - predicted[:14]))
        ratios = np.array(errors[:-1]) / np.array(errors[1:])
        print("first-order errors", errors, "ratios", ratios)
        assert np.all(ratios > 50), (errors, ratios)   # eps^2 -> a factor ~100 per decade


# ------------------------------------------------------------------ request validation
@pytest.mark.parametrize("changes, words", [
    ({"robot": "cassie"}, "unknown robot"),
    ({"w1": float("nan")}, "w1"),
    ({"w2": -1.0}, "w2"),
    ({"w1": 0.0, "w2": 0.0}, "both 0"),
    ({"time_limit": 0.0}, "time_limit"),
    ({"speed": 2.0}, "speed"),
    ({"step_duration": 0.1}, "step_duration"),
    ({"step_length": 1.5}, "step_length"),
    ({"step_length": 0.5, "step_duration": 0.35}, "outside"),
    ({"num_nodes": 20}, "num_nodes"),
    ({"subject": {"height": 1.7}}, "subject"),
])
def test_invalid_requests_say_what_to_fix(changes, words):
    request = PlanRequest(**changes)
    with pytest.raises(ValueError, match=words):
        request.validate()
    with pytest.raises(ValueError):
        plan_gait(request)


def test_unconverged_solve_is_not_success(planner_clock):
    """The time limit spent at the first iteration (by the stepped clock; the real solve takes a second or two):
    no gait, and a message that says so."""
    result = plan_gait(PlanRequest(w1=1.0, w2=1.0, time_limit=10.0))
    assert not result.success and result.gait is None
    assert result.status == "Maximum_WallTime_Exceeded" and result.iterations == 0, result.message
    assert "did not converge" in result.message
    assert planner_clock.reads > 0
