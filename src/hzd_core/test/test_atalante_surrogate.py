"""The numeric exact Hessian of the Atalante saltation surrogate equals CasADi's AD Hessian."""

import casadi as ca
import numpy as np
import pytest

from hzd_core.flat_foot.surrogate import (
    ExplicitSaltation,
    ImplicitSaltation,
    SaltationSurrogateHessian,
    schatten_gradient_numeric,
    schatten_hessian_in_directions,
    schatten_value,
)
from hzd_core.trajopt.schatten import schatten_squared


@pytest.mark.parametrize("rows, cols, p", [(3, 4, 2), (4, 5, 8)])
def test_directional_hessian_matches_the_closed_form(rows, cols, p):
    rng = np.random.default_rng(7 * rows + p)
    top = rng.normal(size=(rows, cols)) * 0.4
    bottom = np.eye(1, cols, cols - 1) * 0.3
    symbol = ca.SX.sym("S", rows, cols)
    _, grad, hess = schatten_squared(symbol, ca.DM(bottom), p)
    grad, hess = (np.array(v) for v in ca.Function("f", [symbol], [grad, hess])(top))
    np.testing.assert_allclose(schatten_gradient_numeric(top, bottom, p).ravel(order="F"), grad.ravel(), rtol=1e-11)
    np.testing.assert_allclose(schatten_hessian_in_directions(top, bottom, p, np.eye(rows * cols)), hess,
                               rtol=1e-10, atol=1e-12)
    # in arbitrary directions D: D^T H D
    directions = rng.normal(size=(rows * cols, 3))
    np.testing.assert_allclose(schatten_hessian_in_directions(top, bottom, p, directions),
                               directions.T @ hess @ directions, rtol=1e-10, atol=1e-12)


def test_callback_hessian_equals_automatic_differentiation_of_the_surrogate():
    """A nonlinear S_top(z) that ignores z[2]: the callback's block is AD's Hessian, zero elsewhere."""
    p, kappa, factor = 4, 2.5, 0.7
    z = ca.SX.sym("z", 6)
    s_top = ca.vertcat(ca.horzcat(ca.sin(z[0]) * z[1], z[3] ** 2, 1 + z[4], z[0] * z[5]),
                       ca.horzcat(z[1] * z[3], ca.cos(z[4]), z[5], 0.5),
                       ca.horzcat(z[0], z[3] * z[4] * z[5], ca.exp(0.3 * z[1]), z[4]))
    bottom = ca.horzcat(ca.DM.zeros(1, 3), 1 / kappa)
    surrogate = kappa**2 * schatten_value(s_top / kappa, bottom, p)
    reference = ca.Function("h", [z], [ca.triu(ca.hessian(surrogate, z)[0])])
    callback = SaltationSurrogateHessian.from_expression(z, s_top, p)
    assert list(callback.index) == [0, 1, 3, 4, 5]
    point = np.array([0.3, -0.8, 11.0, 0.5, 1.2, -0.4])
    got = np.array(callback(point, kappa, factor).full())
    np.testing.assert_allclose(got, factor * np.array(reference(point).full()), rtol=1e-10, atol=1e-10)
    assert not got[2].any() and not got[:, 2].any()
    assert not np.array(callback(point, kappa, 0.0).full()).any()


def _implicit_system():
    """A small S(w, X) affine in X with K(w) X + R(w) = 0 (K square, nonlinear in w), as SX Functions."""
    w, x = ca.SX.sym("w", 4), ca.SX.sym("X", 3, 2)
    kkt = ca.vertcat(ca.horzcat(2 + ca.sin(w[0]), w[1], 0.3),
                     ca.horzcat(0.2 * w[2], 3 + w[3] ** 2, w[0] * w[1]),
                     ca.horzcat(0.1, ca.cos(w[2]), 2.5))
    rhs = ca.vertcat(ca.horzcat(w[0] * w[3], ca.exp(0.2 * w[1])), ca.horzcat(w[2] ** 2, 1.0),
                     ca.horzcat(ca.sin(w[1] * w[3]), w[0]))
    top = ca.vertcat(ca.horzcat(x[0, 0] * w[1] + w[2], x[1, 1] * ca.cos(w[0]), 0.5),
                     ca.horzcat(w[3] ** 2 * x[2, 0], x[0, 1] + x[1, 0] * w[2], w[0] * w[1]))
    functions = (ca.Function("kkt", [w], [kkt]), ca.Function("rhs", [w], [rhs]),
                 ca.Function("s", [w, x], [ca.vec(top)]))
    # the reference: one MX Function of w with the solve inside, differentiated by CasADi
    W = ca.MX.sym("w", 4)
    reference = ca.Function("reference", [W], [functions[2](W, -ca.solve(functions[0](W), functions[1](W)))])
    return functions, reference


def test_the_implicit_saltation_equals_automatic_differentiation_through_the_solve():
    """ImplicitSaltation (X solved numerically, derivatives by the implicit-function theorem and the adjoint)
    against CasADi's AD of the MX function with the solve inside: value, Jacobian, curvature; and the
    callback built on it against AD of the whole surrogate."""
    (kkt, rhs, top), reference = _implicit_system()
    implicit, explicit = ImplicitSaltation(top, kkt, rhs), ExplicitSaltation(reference)
    rng = np.random.default_rng(3)
    for _ in range(3):
        w, weights = rng.normal(size=4) * 0.7, rng.normal(size=6)
        value, jacobian = implicit.values(w)
        expected_value, expected_jacobian = explicit.values(w)
        np.testing.assert_allclose(value, expected_value, rtol=1e-12, atol=1e-13)
        np.testing.assert_allclose(implicit.value(w), expected_value.ravel(), rtol=1e-12, atol=1e-13)
        np.testing.assert_allclose(jacobian, expected_jacobian.toarray(), rtol=1e-11, atol=1e-12)
        np.testing.assert_allclose(implicit.curvature(w, weights), explicit.curvature(w, weights),
                                   rtol=1e-10, atol=1e-11)
    np.testing.assert_allclose(implicit.curvature(w + 0.1, weights), explicit.curvature(w + 0.1, weights),
                               rtol=1e-10, atol=1e-11)       # another point than the last values() call
    p, kappa, factor = 4, 1.7, 0.6
    callback = SaltationSurrogateHessian(4, np.arange(4), implicit, (2, 3), p)
    W = ca.MX.sym("w", 4)
    surrogate = kappa**2 * schatten_value(ca.reshape(reference(W), 2, 3) / kappa,
                                          ca.horzcat(ca.DM.zeros(1, 2), 1 / kappa), p)
    automatic = ca.Function("h", [W], [ca.triu(ca.hessian(surrogate, W)[0])])
    np.testing.assert_allclose(np.array(callback(w, kappa, factor).full()), factor * np.array(automatic(w).full()),
                               rtol=1e-9, atol=1e-10)


def test_the_implicit_saltation_refuses_a_saltation_that_is_not_affine_in_the_solution():
    (kkt, rhs, _), _ = _implicit_system()
    w, x = ca.SX.sym("w", 4), ca.SX.sym("X", 3, 2)
    quadratic = ca.Function("s", [w, x], [ca.vec(x * x)])
    with pytest.raises(ValueError, match="affine"):
        ImplicitSaltation(quadratic, kkt, rhs)
