"""PieceAssembly: constraints, Jacobian and Lagrangian Hessian of mapped pieces equal those of the flat NLP."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from hzd_core.trajopt.assembly import NOT_A_CONSTRAINT, ConstraintRows, PieceAssembly


def test_mapped_pieces_match_the_flat_formulation():
    """Overlapping copies (shared variables, a variable in two copies), a row computed but not imposed,
    rows of the pieces interleaved in the NLP's order, a parameter, and variables in non-increasing order."""
    size = 9
    w, p = ca.SX.sym("w", 4), ca.SX.sym("p", 2)
    # nonlinear in every entry, with cross terms, and a parameter
    link = ca.Function("link", [w, p], [ca.vertcat(w[0] * ca.sin(w[1]) + p[0] * w[2] ** 2,
                                                   ca.exp(w[3] * w[0]) - p[1], w[1] * w[2] * w[3])])
    v = ca.SX.sym("v", 3)
    end = ca.Function("end", [v, p], [ca.vertcat(v[0] ** 3 - v[2] * v[1], p[0] * ca.cos(v[2]))])
    # copies k = 0..2 use x[2k], x[2k+1], x[2k+2] (shared with the next copy) and x[8] (shared by all)
    link_columns = [[2 * k, 2 * k + 1, 2 * k + 2, 8] for k in range(3)]
    rows, link_rows = ConstraintRows(), []
    for k in range(3):
        first = rows.add("a", 2)
        third = rows.add("b", 1) if k != 1 else [NOT_A_CONSTRAINT]      # the middle copy's third row: not imposed
        link_rows.append(np.concatenate([first, third]))
    end_rows = rows.add("end", 2, -1.0, 1.0)
    end_columns = [[7, 0, 5]]                       # not increasing: the Hessian's upper triangle must be mapped

    x, parameters = ca.MX.sym("x", size), ca.MX.sym("p", 2)
    assembly = PieceAssembly(x, parameters)
    assembly.add("link", link, columns=link_columns, rows=link_rows)
    assembly.add("end", end, columns=end_columns, rows=[end_rows])
    lam = ca.MX.sym("lam", rows.size)
    g_value, jacobian = assembly.constraints_and_jacobian(rows.size)
    assembled = ca.Function("assembled", [x, parameters, lam],
                            [assembly.constraints(rows.size), g_value, jacobian, assembly.hessian(lam)])

    # the same NLP written flat in SX, differentiated as a whole
    xs, ps, ls = ca.SX.sym("x", size), ca.SX.sym("p", 2), ca.SX.sym("lam", rows.size)
    flat = [None] * rows.size
    for columns, copy_rows in zip(link_columns, link_rows, strict=True):
        values = link(xs[columns], ps)
        for i, row in enumerate(copy_rows):
            if row != NOT_A_CONSTRAINT:
                flat[row] = values[i]
    for i, value in enumerate(ca.vertsplit(end(xs[end_columns[0]], ps))):
        flat[end_rows[i]] = value
    g = ca.vertcat(*flat)
    reference = ca.Function("flat", [xs, ps, ls], [g, ca.jacobian(g, xs), ca.triu(ca.hessian(ca.dot(ls, g), xs)[0])])

    rng = np.random.default_rng(3)
    point, values, multipliers = rng.normal(size=size), rng.normal(size=2), rng.normal(size=rows.size)
    g1, g2, J, H = assembled(point, values, multipliers)
    g_ref, J_ref, H_ref = reference(point, values, multipliers)
    np.testing.assert_allclose(np.array(g1), np.array(g_ref), rtol=1e-14, atol=1e-14)
    np.testing.assert_allclose(np.array(g2), np.array(g_ref), rtol=1e-14, atol=1e-14)
    np.testing.assert_allclose(np.array(ca.densify(J)), np.array(ca.densify(J_ref)), rtol=1e-13, atol=1e-13)
    np.testing.assert_allclose(np.array(ca.densify(H)), np.array(ca.densify(H_ref)), rtol=1e-13, atol=1e-13)
    assert H.sparsity().is_triu(), "IPOPT takes the upper triangle"
    lower, upper = rows.bounds()
    assert list(lower[end_rows]) == [-1.0, -1.0] and list(upper[rows.indices("a")]) == [0.0] * 6


def test_every_row_filled_exactly_once():
    x, p = ca.MX.sym("x", 2), ca.MX.sym("p", 1)
    w = ca.SX.sym("w", 1)
    piece = ca.Function("piece", [w, ca.SX.sym("p", 1)], [w**2])
    assembly = PieceAssembly(x, p)
    assembly.add("piece", piece, columns=[[0], [1]], rows=[[0], [0]])          # row 0 twice, row 1 never
    with pytest.raises(AssertionError, match="filled twice"):
        assembly.constraints(2)


def test_constraint_rows_round_trip_through_plain_data():
    rows = ConstraintRows()
    rows.add("dynamics", 3)
    rows.add("friction", 2, -np.inf, 0.0)
    rows.add("dynamics", 1, 0.5, np.inf)
    again = ConstraintRows.from_dict(rows.to_dict())
    assert again.groups == rows.groups and again.size == rows.size == 6
    for a, b in zip(again.bounds(), rows.bounds(), strict=True):
        np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(again.indices("dynamics"), [0, 1, 2, 5])
