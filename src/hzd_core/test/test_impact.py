"""One impact and one saltation for every robot: the NLPs' lifted forms agree with the reset map's AD,
the CasADi and numpy saltation are one formula, and a grazing impact is refused."""

import casadi as ca
import numpy as np
import pytest

from hzd_core.hybrid import impact_event, reset_configuration
from hzd_core.impact import PlasticImpact, lifted_saltation_top
from hzd_core.planar.model import amber_model
from hzd_core.saltation import GrazingImpactError, extended_saltation, saltation_top


@pytest.fixture(scope="module")
def amber_state():
    model = amber_model()
    rng = np.random.default_rng(3)
    q = np.array([0.0, 0.8, 0.05, 0.3, 0.4, -0.2, 0.5]) + 0.05 * rng.normal(size=7)
    dq = rng.normal(size=7)
    return model, q, dq, rng


def test_explicit_impact_solves_the_implicit_residual(amber_state):
    model, q, dq, _ = amber_state
    impact = impact_event(model).impact
    dq_plus, impulse = (np.array(v).ravel() for v in impact.function(q, dq))
    residual, _ = impact.residual(q, dq, dq_plus, impulse)
    np.testing.assert_allclose(np.array(residual).ravel(), 0.0, atol=1e-12)
    np.testing.assert_allclose(impact.impulse(q, dq), impulse, atol=1e-12)


def test_lifted_reset_jacobian_and_saltation_match_the_reset_maps_ad(amber_state):
    """The NLPs' form (impact Jacobian by the implicit-function theorem) against AD of the explicit reset."""
    model, q, dq, rng = amber_state
    event = impact_event(model)
    impact = event.impact
    dq_plus, impulse = (np.array(v).ravel() for v in impact.function(q, dq))
    sensitivity = -np.linalg.solve(np.array(impact.kkt(q)), np.array(impact.residual(q, dq, dq_plus, impulse)[1]))
    x = np.concatenate([q, dq])
    F_minus = np.concatenate([dq, rng.normal(size=7)])
    assert abs(float(np.array(event.guard.gradient(x)).ravel() @ F_minus)) > 0.05, "pick a transversal crossing"
    F_plus = rng.normal(size=14)
    q_sym = ca.SX.sym("q", 7)
    top = ca.Function("top", [q_sym], [lifted_saltation_top(
        position_reset=lambda v: reset_configuration(model, v), guard_height=lambda v: model.swing_foot(v)[1],
        relabel=model.relabel, q_minus=q_sym, F_minus=ca.DM(F_minus), F_plus=ca.DM(F_plus),
        impact_jacobian=ca.DM(sensitivity))])
    terms = event.saltation(x, F_minus, F_plus)
    np.testing.assert_allclose(np.array(top(q)), np.hstack([terms.S, terms.S_g[:, None]]), atol=1e-9)


def test_symbolic_and_numeric_saltation_are_one_formula():
    rng = np.random.default_rng(5)
    J_delta, J_h, F_minus, F_plus = rng.normal(size=(6, 6)), rng.normal(size=6), rng.normal(size=6), rng.normal(size=6)
    S, S_g, _ = extended_saltation(J_delta, J_h, F_minus, F_plus)
    symbolic = saltation_top(ca.DM(J_delta), ca.DM(J_h), ca.DM(F_minus), ca.DM(F_plus))
    np.testing.assert_allclose(np.array(symbolic), np.hstack([S, S_g[:, None]]), rtol=1e-13, atol=1e-13)


def test_grazing_is_refused_numerically_and_floored_only_for_a_guess():
    J_delta, J_h = np.eye(2), np.array([1.0, 0.0])
    F_minus, F_plus = np.array([0.0, -9.81]), np.array([0.0, -9.81])
    with pytest.raises(GrazingImpactError):
        extended_saltation(J_delta, J_h, F_minus, F_plus)
    floored = np.array(saltation_top(ca.DM(J_delta), ca.DM(J_h), ca.DM(F_minus), ca.DM(F_plus), rate_floor=1e-3))
    assert np.all(np.isfinite(floored))
    assert not np.all(np.isfinite(np.array(saltation_top(ca.DM(J_delta), ca.DM(J_h), ca.DM(F_minus),
                                                         ca.DM(F_plus)))))


def test_an_impact_on_a_planted_foot_is_the_kinetic_energy_projection(amber_state):
    """The hybrid engine's push: the nearest velocity (metric M) with the stance foot at rest."""
    model, q, dq, _ = amber_state
    projected = np.array(PlasticImpact(model.mass_matrix, model.stance_jacobian).function(q, dq)[0]).ravel()
    mass, jacobian = np.array(model.mass_matrix(q)), np.array(model.stance_jacobian(q))
    inverse_mass_jt = np.linalg.solve(mass, jacobian.T)
    expected = dq - inverse_mass_jt @ np.linalg.solve(jacobian @ inverse_mass_jt, jacobian @ dq)
    np.testing.assert_allclose(projected, expected, atol=1e-10)
