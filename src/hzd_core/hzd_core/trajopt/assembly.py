"""A sparse NLP assembled from small repeated pieces: per-node, per-interval and boundary constraints.

Why: written as one flat SX expression, the AMBER gait NLP is a graph of ~700 000 nodes (every
collocation node inlines the whole 7-DOF dynamics); differentiating it twice took 1.3 s of the 2.2 s
NLP build, and saving it as CasADi Functions gave 90 MB that took longer to load than to rebuild.
Here each kind of piece is a small SX Function ``c(w, p)`` of its own few variables ``w`` (one node's
``q, dq, ddq, u, lambda`` and the shared Bezier coefficients, say). Its Jacobian ``dc/dw`` and the
Hessian of ``lam . c`` are derived once, on the small function, and mapped over the piece's copies
(``Function.map``); the NLP's constraint vector, Jacobian and Lagrangian Hessian are the copies'
outputs scattered into place by constant index maps. The derivatives are exactly those of the flat
formulation (the same expressions, differentiated piecewise); the MX graphs are a few hundred nodes,
quick to build, to serialise and to load.

    rows = ConstraintRows()                        # the NLP's constraint order, groups and bounds
    assembly = PieceAssembly(x, p)                 # x, p: MX symbols of the whole NLP
    assembly.add("node", node_constraints, columns=node_columns, rows=node_rows)   # columns, rows: per copy
    ...
    g = assembly.constraints(rows.size)
    g, jacobian = assembly.constraints_and_jacobian(rows.size)
    hessian = assembly.hessian(lam_g)              # upper triangle of d2 (lam_g . g) / dx2
"""

from __future__ import annotations

import casadi as ca
import numpy as np

NOT_A_CONSTRAINT = -1     # a piece output that is computed but not imposed at this copy


class ConstraintRows:
    """The NLP's constraint rows in order: named groups (for residual reports) and their bounds."""

    def __init__(self):
        self.groups: dict[str, list[slice]] = {}
        self._lower: list[np.ndarray] = []
        self._upper: list[np.ndarray] = []
        self.size = 0

    def add(self, group: str, size: int, lower=0.0, upper=None) -> np.ndarray:
        """Allocate ``size`` rows of ``group`` with bounds ``lower <= g <= upper`` (equality when upper is None)."""
        upper = lower if upper is None else upper
        self._lower.append(np.broadcast_to(np.asarray(lower, dtype=float), (size,)).copy())
        self._upper.append(np.broadcast_to(np.asarray(upper, dtype=float), (size,)).copy())
        self.groups.setdefault(group, []).append(slice(self.size, self.size + size))
        rows = np.arange(self.size, self.size + size)
        self.size += size
        return rows

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        return np.concatenate(self._lower), np.concatenate(self._upper)

    def indices(self, group: str) -> np.ndarray:
        return np.concatenate([np.arange(s.start, s.stop) for s in self.groups[group]])

    def to_dict(self) -> dict:
        """Plain numbers (JSON) for the NLP cache; :meth:`from_dict` gives the same rows back."""
        lower, upper = self.bounds()
        return {"groups": {name: [[s.start, s.stop] for s in slices] for name, slices in self.groups.items()},
                "lower": lower.tolist(), "upper": upper.tolist()}

    @classmethod
    def from_dict(cls, data: dict) -> ConstraintRows:
        rows = cls()
        rows.groups = {name: [slice(int(a), int(b)) for a, b in spans] for name, spans in data["groups"].items()}
        rows._lower, rows._upper = [np.array(data["lower"], dtype=float)], [np.array(data["upper"], dtype=float)]
        rows.size = rows._lower[0].size
        if rows._upper[0].size != rows.size or any(s.stop > rows.size for spans in rows.groups.values() for s in spans):
            raise ValueError("inconsistent constraint rows")
        return rows


class PieceAssembly:
    """Constraints ``g(x, p)``, their Jacobian and the Hessian of ``lam_g . g`` from mapped pieces."""

    def __init__(self, x: ca.MX, p: ca.MX):
        self.x, self.p = x, p
        self._pieces: list[dict] = []

    def add(self, name: str, function: ca.Function, *, columns, rows, cse: bool | None = None) -> None:
        """Add ``len(columns)`` copies of ``function(w, p) -> c`` (SX, one copy).

        ``columns[k]`` are the indices in ``x`` of the entries of ``w`` in copy ``k``; ``rows[k]`` the
        constraint rows of the entries of ``c`` in copy ``k``, or NOT_A_CONSTRAINT. Every constraint row
        must be filled by exactly one piece output. ``cse``: common subexpression elimination of the
        piece's derivatives (default: when it has several copies).
        """
        columns, rows = np.atleast_2d(np.asarray(columns, dtype=int)), np.atleast_2d(np.asarray(rows, dtype=int))
        copies, size_in = columns.shape
        size_out = function.size1_out(0)
        assert function.size1_in(0) == size_in and rows.shape == (copies, size_out), name
        w, p = ca.SX.sym("w", size_in), ca.SX.sym("p", function.size1_in(1))
        lam = ca.SX.sym("lam", size_out)
        c = function(w, p)
        # AD repeats subexpressions (the mass matrix's trigonometry in every derivative): common
        # subexpression elimination halves the instructions. It pays where the piece is evaluated at
        # every node; for a single copy (the boundary) it would cost more build time than it saves.
        simplify = ca.cse if (copies > 1 if cse is None else cse) else (lambda expression: expression)
        jacobian = simplify(ca.jacobian(c, w))
        # upper triangle in w's order; the scatter below moves each entry to the upper triangle in x's order
        hessian = simplify(ca.triu(ca.hessian(ca.dot(lam, c), w)[0]))
        value = ca.Function(f"{name}_g", [w, p], [c])
        with_jacobian = ca.Function(f"{name}_jac_g", [w, p], [c, jacobian])
        lagrangian_hessian = ca.Function(f"{name}_hess_l", [w, p, lam], [hessian])
        # one call per copy (serial map); p is shared by all copies (reduce_in), w and lam are per copy
        self._pieces.append({
            "name": name, "columns": columns, "rows": rows,
            "value": value.map(f"{name}_g_map", "serial", copies, [1], []),
            "jacobian": with_jacobian.map(f"{name}_jac_g_map", "serial", copies, [1], []),
            "hessian": lagrangian_hessian.map(f"{name}_hess_l_map", "serial", copies, [1], []),
            "jacobian_pattern": jacobian.sparsity(), "hessian_pattern": hessian.sparsity(),
        })

    # ------------------------------------------------------------------ pieces' inputs
    def _inputs(self, piece) -> ca.MX:
        columns = piece["columns"]
        copies, size_in = columns.shape
        return ca.reshape(self.x[columns.ravel().tolist()], size_in, copies)   # copy k = column k

    @staticmethod
    def _scatter_rows(pieces, num_rows) -> list[int]:
        """For each constraint row, the position of its value in the pieces' stacked outputs."""
        source = np.full(num_rows, -1)
        filled = np.zeros(num_rows, dtype=int)
        offset = 0
        for piece in pieces:
            rows = piece["rows"].ravel()          # copy-major, as vec() of the mapped (size_out x copies) output
            imposed = rows != NOT_A_CONSTRAINT
            source[rows[imposed]] = offset + np.flatnonzero(imposed)
            np.add.at(filled, rows[imposed], 1)
            offset += rows.size
        assert np.all(filled <= 1), "a constraint row filled twice"
        assert np.all(filled == 1), "constraint rows that no piece fills"
        return source.tolist()

    def constraints(self, num_rows: int) -> ca.MX:
        stacked = ca.vertcat(*[ca.vec(piece["value"](self._inputs(piece), self.p)) for piece in self._pieces])
        return stacked[self._scatter_rows(self._pieces, num_rows)]

    def constraints_and_jacobian(self, num_rows: int) -> tuple[ca.MX, ca.MX]:
        """``g`` and ``dg/dx`` (sparse, ``num_rows x len(x)``)."""
        values, nonzeros, rows, cols, sources, offset = [], [], [], [], [], 0
        for piece in self._pieces:
            value, jacobian = piece["jacobian"](self._inputs(piece), self.p)
            values.append(ca.vec(value))
            nonzeros.append(ca.sparsity_cast(jacobian, ca.Sparsity.dense(jacobian.nnz(), 1)))
            local_rows, local_cols = (np.array(index) for index in piece["jacobian_pattern"].get_triplet())
            nnz = local_rows.size
            for k, (copy_columns, copy_rows) in enumerate(zip(piece["columns"], piece["rows"], strict=True)):
                global_rows = copy_rows[local_rows]
                imposed = global_rows != NOT_A_CONSTRAINT
                rows.append(global_rows[imposed])
                cols.append(copy_columns[local_cols][imposed])
                sources.append(offset + k * nnz + np.flatnonzero(imposed))
            offset += nnz * len(piece["columns"])
        g = ca.vertcat(*values)[self._scatter_rows(self._pieces, num_rows)]
        rows, cols, sources = np.concatenate(rows), np.concatenate(cols), np.concatenate(sources)
        order = np.lexsort((rows, cols))          # CasADi's nonzero order: column-major
        pattern = ca.Sparsity.triplet(num_rows, self.x.numel(), rows[order].tolist(), cols[order].tolist())
        assert pattern.nnz() == rows.size, "two pieces write the same Jacobian entry"
        jacobian = ca.MX(pattern, ca.vertcat(*nonzeros)[sources[order].tolist()])
        return g, jacobian

    def hessian(self, lam_g: ca.MX) -> ca.MX:
        """Upper triangle of ``d2 (lam_g . g) / dx2``: every copy's block, summed where blocks overlap."""
        padded = ca.vertcat(lam_g, 0)              # the multiplier of a NOT_A_CONSTRAINT output is 0
        zero = lam_g.numel()
        nonzeros, rows, cols, sources, offset = [], [], [], [], 0
        for piece in self._pieces:
            multipliers = np.where(piece["rows"] == NOT_A_CONSTRAINT, zero, piece["rows"])
            copies, size_out = multipliers.shape
            lam = ca.reshape(padded[multipliers.ravel().tolist()], size_out, copies)
            block = piece["hessian"](self._inputs(piece), self.p, lam)
            nonzeros.append(ca.sparsity_cast(block, ca.Sparsity.dense(block.nnz(), 1)))
            local_rows, local_cols = (np.array(index, dtype=int) for index in piece["hessian_pattern"].get_triplet())
            nnz = local_rows.size
            for k, copy_columns in enumerate(piece["columns"]):
                a, b = copy_columns[local_rows], copy_columns[local_cols]
                rows.append(np.minimum(a, b))
                cols.append(np.maximum(a, b))
                sources.append(offset + k * nnz + np.arange(nnz))
            offset += nnz * copies
        rows, cols, sources = np.concatenate(rows), np.concatenate(cols), np.concatenate(sources)
        size = self.x.numel()
        # entries of several copies (shared variables, a node in two intervals) add up: nonzero j of the
        # result is sum_i A[j, i] v[i] with a constant 0/1 matrix A
        unique, target = np.unique(cols * size + rows, return_inverse=True)
        pattern = ca.Sparsity.triplet(size, size, (unique % size).tolist(), (unique // size).tolist())
        summation = ca.DM(ca.Sparsity.triplet(unique.size, offset, target.tolist(), sources.tolist()), 1.0)
        return ca.MX(pattern, ca.mtimes(summation, ca.vertcat(*nonzeros)))



# The rows one Hermite-Simpson interval fills, in the order of its defects.
COLLOCATION_GROUPS = ("collocation_q", "interpolation_q", "collocation_dq", "interpolation_dq")


def split(vector, sizes) -> list:
    """Consecutive pieces of ``vector`` of the given sizes."""
    ends = np.cumsum(sizes)
    assert ends[-1] == vector.shape[0], (ends[-1], vector.shape)
    return [vector[end - size:end] for size, end in zip(sizes, ends, strict=True)]


def hermite_simpson_interval(n: int, intervals: int) -> ca.Function:
    """One interval of a gait NLP: ``w = (q, dq, ddq at its start, midpoint and end; T)`` -> the
    Hermite-Simpson defects of q (from dq) and of dq (from ddq), in ``COLLOCATION_GROUPS`` order;
    ``T / intervals`` is the interval's length. (The piece's ``p``, the NLP's 3 parameters, is unused.)"""
    w, parameters = ca.SX.sym("w", 9 * n + 1), ca.SX.sym("p", 3)
    qa, qm, qb, va, vm, vb, aa, am, ab, T = split(w, [n] * 9 + [1])
    h = T / intervals
    defects = []
    for pa, pm, pb, ua, um, ub in ((qa, qm, qb, va, vm, vb), (va, vm, vb, aa, am, ab)):
        defects += [pb - pa - h / 6 * (ua + 4 * um + ub), pm - (pa + pb) / 2 - h / 8 * (ua - ub)]
    return ca.Function("interval_constraints", [w, parameters], [ca.vertcat(*defects)])


def add_collocation_intervals(assembly: PieceAssembly, rows: ConstraintRows, index: dict, *, n: int,
                              intervals: int, coordinates=None) -> None:
    """The Hermite-Simpson intervals of a gait NLP with ``n`` coordinates, one copy each: interval ``i``
    reads nodes ``2i, 2i+1, 2i+2`` of ``q``, ``dq``, ``ddq`` (column-major) and the step time ``T`` from
    ``index`` (variable name -> indices in x) and fills a new row per coordinate of each of
    ``COLLOCATION_GROUPS``. ``coordinates``: the rows of ``q`` collocated (default all ``n``)."""
    coordinates = np.arange(n) if coordinates is None else np.asarray(coordinates, dtype=int)
    interval_rows, interval_columns = [], []
    for i in range(intervals):
        interval_rows.append(np.concatenate([rows.add(group, coordinates.size) for group in COLLOCATION_GROUPS]))
        interval_columns.append(np.concatenate(
            [index[name][coordinates][:, [2 * i, 2 * i + 1, 2 * i + 2]].ravel(order="F")
             for name in ("q", "dq", "ddq")] + [index["T"]]))
    assembly.add("interval", hermite_simpson_interval(coordinates.size, intervals), columns=interval_columns,
                 rows=interval_rows)
