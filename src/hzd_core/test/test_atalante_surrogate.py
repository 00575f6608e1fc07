"""The numeric exact Hessian of the Atalante saltation surrogate equals CasADi's AD Hessian."""

import casadi as ca
import numpy as np
import pytest

from hzd_core.trajopt.atalante_surrogate import (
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
