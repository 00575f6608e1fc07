"""The Schatten surrogate of sigma_max(S_e)^2 for a flat-foot biped's saltation matrix, and its exact Hessian
(37 x 37 for the exoskeleton).

Same surrogate as AMBER's (:mod:`hzd_core.trajopt.schatten`): ``phi = trace((S^T S)^p)^(1/p)``
with ``S = [S_top; e_last^T / kappa]`` and only ``S_top`` variable.

Why a numeric Hessian, and why not lifted: ``S_top`` has 36 x 37 = 1332 entries. Lifting them
(and, on top, the Gram matrix) as NLP variables made the objective's Hessian a dense block over
those variables, and MUMPS factorised a dense front of ~2000 rows in every IPOPT iteration:
2.2 s an iteration, 270 s a gait. ``S_top`` is a function of only 96 decision variables ``w`` (the
pre-/post-impact node states and the impulse; the impact Jacobian is solved inside, see
:class:`ImplicitSaltation`), so the NLP keeps ``S_top(w)`` as a function and
:class:`SaltationSurrogateHessian` returns the exact Hessian of ``kappa^2 phi(S_top(w) / kappa)`` over
``w`` by the chain rule,

    H_w = J^T H_phi J + sum_ij (d phi / d S_ij) d^2 S_ij / dw^2,     J = d vec(S_top) / dw,

with ``J^T H_phi J`` computed in the directions ``J`` (:func:`schatten_hessian_in_directions`,
never forming the 1332 x 1332 ``H_phi``) and the second term from the saltation's own derivatives for
the numeric weights ``G``. The KKT matrix then has a dense 96 x 96 block: ~30 ms an evaluation, ~25 ms
of linear algebra an iteration. (With the impact Jacobian lifted as variables, ``w`` would have ~740
entries: a dense ~740 block, 0.17 s of linear algebra an iteration.)
"""

from __future__ import annotations

import casadi as ca
import numpy as np
from scipy import sparse

from hzd_core.trajopt.blas_threads import single_threaded


def schatten_value(s_top, s_bottom, p: int):
    """phi(S) = trace((S^T S)^p)^(1/p) as a CasADi expression (SX or MX)."""
    full = ca.vertcat(s_top, s_bottom)
    gram = full.T @ full
    power = gram
    for _ in range(p - 1):
        power = power @ gram
    return ca.trace(power) ** (1.0 / p)


def _powers(s_top: np.ndarray, s_bottom: np.ndarray, p: int) -> list[np.ndarray]:
    """[A^0, A^1, ..., A^p] for A = S^T S."""
    full = np.vstack([s_top, s_bottom])
    gram = full.T @ full
    powers = [np.eye(gram.shape[0]), gram]
    for _ in range(p - 1):
        powers.append(powers[-1] @ gram)
    return powers


def schatten_gradient_numeric(s_top: np.ndarray, s_bottom: np.ndarray, p: int) -> np.ndarray:
    """d phi / d S_top (same shape as ``s_top``): (1/p) g^(1/p - 1) 2p S_top A^(p-1), g = trace(A^p)."""
    powers = _powers(s_top, s_bottom, p)
    g = float(np.trace(powers[p]))
    return g ** (1.0 / p - 1) * 2.0 * (s_top @ powers[p - 1])


def schatten_hessian_in_directions(s_top: np.ndarray, s_bottom: np.ndarray, p: int, directions) -> np.ndarray:
    """``D^T H_phi D`` for the columns of ``directions`` (each a column-major vec of an S_top perturbation;
    a dense array or a scipy sparse matrix).

    With ``A = S^T S = V diag(lam) V^T``, ``g = trace(A^p)`` and ``dA[E] = E^T S + S^T E`` (E: zero bottom row),

        d^2 g [E, F] = 2p <E A^(p-1), F> + p sum_{r=0}^{p-2} <A^r dA[E] A^(p-2-r), dA[F]> = <H_g[E], F>,
        H_g[E] = 2p (Et diag(lam^(p-1)) + P (Gamma o dAt[E])) V^T,

    in the eigenbasis (``Et = E V``, ``P = S_top V``, ``dAt = V^T dA V = Et^T P + P^T Et``,
    ``Gamma_ij = sum_r lam_i^r lam_j^(p-2-r)``), so ``d^2 g = D^T [vec H_g[E_k]]_k``: the Hessian applied
    to each direction (37 x 37 products, stacked into single BLAS calls), then one sparse product with
    ``D^T``. No 1332 x 1332 matrix. (The Jacobian ``D`` of the Atalante saltation matrix has 2 % nonzeros:
    this is ~5x fewer operations than the rank-(1332 + 703) product ``F F^T`` it replaces.)
    ``phi = g^(1/p)``: ``d^2 phi = (1/p) g^(1/p-1) d^2 g + (1/p)(1/p - 1) g^(1/p-2) dg dg^T``.
    """
    rows, cols = s_top.shape
    directions = sparse.csr_matrix(directions)
    count = directions.shape[1]
    full = np.vstack([s_top, s_bottom])
    lam, basis = np.linalg.eigh(full.T @ full)
    lam = np.maximum(lam, 0.0)                                   # A is PSD; clip round-off
    g = float(np.sum(lam**p))
    projected = s_top @ basis                                    # P = S_top V
    # the directions E_k stacked as (rows, count, cols), row-major: E_k[r, c] at [r, k, c]
    entries = directions.tocoo()
    row, col = entries.row % rows, entries.row // rows
    stacked = sparse.csr_matrix((entries.data, (row * count + entries.col, col)), shape=(rows * count, cols))
    rotated = (stacked @ basis).reshape(rows, count, cols)         # Et_k = E_k V
    # dAt_k = Et_k^T P + P^T Et_k; (P^T Et_k)[a, b] at [a, k, b], one product for all k
    half = (projected.T @ rotated.reshape(rows, count * cols)).reshape(cols, count, cols)
    gram_change = half + half.transpose(2, 1, 0)
    dg = p * np.einsum("jkj,j->k", gram_change, lam ** (p - 1))
    gamma = sum(np.outer(lam**r, lam ** (p - 2 - r)) for r in range(p - 1))
    weighted = (gamma[:, None, :] * gram_change).reshape(cols, count * cols)     # Gamma o dAt_k
    applied = rotated * lam ** (p - 1) + (projected @ weighted).reshape(rows, count, cols)
    # H_g[E_k] / 2p = applied_k V^T, as a column-major vec per direction: (cols * rows, count)
    hessian_applied = (applied.reshape(rows * count, cols) @ basis.T).reshape(rows, count, cols)
    vectors = hessian_applied.transpose(2, 0, 1).reshape(cols * rows, count)
    d2g = 2.0 * p * (directions.T @ vectors)
    d2g = 0.5 * (d2g + d2g.T)                                    # symmetric up to round-off
    return (1.0 / p) * g ** (1.0 / p - 1) * d2g + (1.0 / p) * (1.0 / p - 1) * g ** (1.0 / p - 2) * np.outer(dg, dg)


class _BufferedOutputs:
    """Call a CasADi Function on numpy vectors through its buffers; outputs as dense numpy arrays, or as
    scipy CSC matrices (CasADi's own column-compressed layout: no scatter) for the indices in ``sparse_outputs``.

    (Converting the DM outputs -- a 1332 x 729 Jacobian, a 729 x 729 Hessian -- to numpy took
    ~80 ms an evaluation; the buffers plus a precomputed scatter take a few.)
    """

    def __init__(self, function: ca.Function, sparse_outputs=()):
        self.function = function
        self._buffer, self._evaluate = function.buffer()
        self._outputs = []
        for i in range(function.n_out()):
            sparsity = function.sparsity_out(i)
            nonzeros = np.zeros(sparsity.nnz())
            self._buffer.set_res(i, memoryview(nonzeros))
            if i in sparse_outputs:
                layout = (np.array(sparsity.row(), dtype=np.int32), np.array(sparsity.colind(), dtype=np.int32))
                self._outputs.append((nonzeros, layout, sparsity.shape))
                continue
            rows, cols = sparsity.get_triplet()
            flat = np.array(rows, dtype=int) + sparsity.size1() * np.array(cols, dtype=int)   # column-major
            self._outputs.append((nonzeros, flat, sparsity.shape))

    def __call__(self, *args) -> list:
        inputs = [np.ascontiguousarray(a, dtype=np.float64) for a in args]    # kept alive during the call
        for i, value in enumerate(inputs):
            self._buffer.set_arg(i, memoryview(value))
        self._evaluate()
        results = []
        for nonzeros, layout, shape in self._outputs:
            if isinstance(layout, tuple):
                results.append(sparse.csc_matrix((nonzeros.copy(), *layout), shape=shape))
                continue
            dense = np.zeros(shape[0] * shape[1])
            dense[layout] = nonzeros
            results.append(dense.reshape(shape, order="F"))
        return results


class ExplicitSaltation:
    """``vec(S_top)(w)`` given as one CasADi Function of ``w``: its value, Jacobian and ``d^2 <G, S_top> / dw^2``."""

    def __init__(self, saltation: ca.Function):
        # the symbols of the function's kind (an MX one may hold a linear solve that SX would expand)
        w = (ca.MX if saltation.is_a("MXFunction") else ca.SX).sym("w", saltation.size1_in(0))
        s_w = saltation(w)
        # the Jacobian stays sparse (2 % nonzeros for Atalante): schatten_hessian_in_directions uses that
        self._values = _BufferedOutputs(ca.Function("saltation_and_jacobian", [w], [s_w, ca.jacobian(s_w, w)]),
                                        sparse_outputs=(1,))
        weights = type(w).sym("G", s_w.shape[0])
        self._curvature = _BufferedOutputs(ca.Function("saltation_curvature", [w, weights],
                                                    [ca.hessian(ca.dot(weights, s_w), w)[0]]))

    def values(self, w):
        """(vec S_top, d vec S_top / dw as a scipy CSC matrix)."""
        return self._values(w)

    def curvature(self, w, weights) -> np.ndarray:
        """d^2 <weights, vec S_top> / dw^2 (dense)."""
        return self._curvature(w, weights)[0]


class ImplicitSaltation:
    """``vec(S_top)(w) = F(w, X(w))`` with ``X`` the solution of ``K(w) X + R(w) = 0`` (``K`` square), ``F``
    and ``R`` affine in ``X``: the exoskeleton's saltation matrix from its impact Jacobian ``X = d(dq+,
    Lambda)/dx-``, which the impact's KKT matrix ``K(q-)`` defines (implicit-function theorem).

    Why not one Function of ``w`` with the solve inside: CasADi's MX derivatives through the solve took
    60 ms (Jacobian) + 95 ms (curvature) an evaluation and 8 s to build. Here every derivative is of SX
    expressions in ``(w, X)`` with ``X`` an independent symbol, and the solve is numeric (24 x 24):

        dS/dw = F_w + F_X D,          D = dX/dw = -K^{-1} c_w,          c(w, X) = vec(K(w) X + R(w)),
        d^2 <G, S>/dw^2 = L_ww + L_wX D + D^T L_Xw     (L = <G, F> + <mu, c>,  K^T mu = -F_X^T G),

    the adjoint ``mu`` cancelling the second derivative of ``X`` and ``L_XX = 0`` because ``F`` and ``c`` are
    affine in ``X`` (checked when built). ``saltation(w, X)``, ``kkt(w)`` and ``rhs(w)``: SX Functions.
    """

    def __init__(self, saltation: ca.Function, kkt: ca.Function, rhs: ca.Function):
        self.functions = (kkt, rhs, saltation)
        w = ca.SX.sym("w", saltation.size1_in(0))
        size, columns = rhs.size_out(0)
        x = ca.SX.sym("X", size, columns)
        self.shape = (size, columns)
        s, c = saltation(w, x), ca.vec(kkt(w) @ x + rhs(w))
        x_vec = ca.vec(x)
        self._system = _BufferedOutputs(ca.Function("implicit_system", [w], [kkt(w), rhs(w)]))
        self._first = _BufferedOutputs(ca.Function("implicit_first", [w, x], [s, ca.jacobian(s, w),
                                                                                 ca.jacobian(s, x_vec),
                                                                                 ca.jacobian(c, w)]),
                                       sparse_outputs=(1, 2, 3))
        weights, adjoint = ca.SX.sym("G", s.shape[0]), ca.SX.sym("mu", c.shape[0])
        lagrangian = ca.dot(weights, s) + ca.dot(adjoint, c)
        # L_Xw from the X-gradient (K and F_X: no derivative of R in it), 10x faster to derive than d/dX of the
        # w-gradient; L_ww by CasADi's hessian (third derivatives of the mass matrix through R: ~1 s)
        gradient_x = ca.gradient(lagrangian, x_vec)
        if ca.jacobian(gradient_x, x_vec).nnz():
            raise ValueError("ImplicitSaltation needs S and the implicit equation affine in X")
        self._second = _BufferedOutputs(ca.Function("implicit_second", [w, x, weights, adjoint],
                                                    [ca.hessian(lagrangian, w)[0], ca.jacobian(gradient_x, w)]),
                                        sparse_outputs=(1,))
        self._point = None          # (w, K, X, F_X, D) of the last values() call, for curvature() at that w

    def _solution(self, w):
        """(K(w), X(w)), numerically."""
        kkt, rhs = self._system(w)
        return kkt, -np.linalg.solve(kkt, rhs)

    def value(self, w) -> np.ndarray:
        """vec S_top(w) alone (no derivatives)."""
        w = np.array(w, dtype=float)
        _, x = self._solution(w)
        return np.array(self.functions[2](w, x)).ravel()

    def values(self, w):
        """(vec S_top, d vec S_top / dw, dense)."""
        w = np.array(w, dtype=float)
        kkt, x = self._solution(w)
        s, s_w, s_x, c_w = self._first(w, x.ravel(order="F"))
        rows, columns = self.shape
        # D: each column of c_w is vec of a (rows x columns) block; K^{-1} acts on its rows
        blocks = c_w.toarray().reshape(rows, columns * w.size, order="F")
        change = -np.linalg.solve(kkt, blocks).reshape(rows * columns, w.size, order="F")
        self._point = (w, kkt, x, s_x, change)
        return s, s_w.toarray() + s_x @ change

    def curvature(self, w, weights) -> np.ndarray:
        """d^2 <weights, vec S_top> / dw^2 (dense), along the solution X(w)."""
        if self._point is None or not np.array_equal(self._point[0], w):
            self.values(w)
        _, kkt, x, s_x, change = self._point
        rows, columns = self.shape
        adjoint = -np.linalg.solve(kkt.T, (s_x.T @ weights).reshape(rows, columns, order="F"))
        l_ww, l_xw = self._second(w, x.ravel(order="F"), weights, adjoint.ravel(order="F"))
        cross = (l_xw.T @ change)
        return l_ww + cross + cross.T


class SaltationSurrogateHessian(ca.Callback):
    """(z, kappa, factor) -> upper triangle of factor * Hessian_z of kappa^2 phi(S_top(z) / kappa).

    ``saltation``: ``w -> vec(S_top)`` of the entries ``w = z[index]`` (sorted) that S_top depends on, as an
    :class:`ExplicitSaltation`, an :class:`ImplicitSaltation` or a CasADi Function (made explicit); only they get
    Hessian entries, a dense block over them. ``size``: len(z).
    """

    def __init__(self, size: int, index, saltation, shape, p: int,
                 name: str = "saltation_surrogate_hessian"):
        ca.Callback.__init__(self)
        self.p = int(p)
        self.size = int(size)
        self.shape = tuple(shape)
        self.index = np.asarray(index, dtype=int)
        self.saltation = ExplicitSaltation(saltation) if isinstance(saltation, ca.Function) else saltation
        first, second = np.triu_indices(self.index.size)
        self._sparsity = ca.Sparsity.triplet(self.size, self.size, self.index[first].tolist(),
                                             self.index[second].tolist())
        # the output's nonzeros in CasADi's (column-major) order, as (a, b) positions in w
        position = np.full(self.size, -1)
        position[self.index] = np.arange(self.index.size)
        row, col = self._sparsity.get_triplet()
        self._pick_flat = position[np.array(row)] * self.index.size + position[np.array(col)]
        self.construct(name, {})

    @classmethod
    def from_expression(cls, z: ca.SX, s_top: ca.SX, p: int, name: str = "saltation_surrogate_hessian"):
        """The callback for ``S_top`` given as an SX expression of the whole decision vector ``z``."""
        pattern = ca.jacobian_sparsity(ca.vec(s_top), z)
        index = np.unique(np.array(pattern.get_triplet()[1], dtype=int))      # the z entries S_top uses
        w = ca.SX.sym("w", index.size)
        saltation = ca.Function("saltation_of_w", [w], [ca.substitute(ca.vec(s_top), z[index.tolist()], w)])
        return cls(z.shape[0], index, saltation, s_top.shape, p, name)

    def get_n_in(self):
        return 3

    def get_n_out(self):
        return 1

    def get_sparsity_in(self, i):
        return ca.Sparsity.dense(self.size, 1) if i == 0 else ca.Sparsity.dense(1, 1)

    def get_sparsity_out(self, i):
        return self._sparsity

    def hessian_block(self, w: np.ndarray, kappa: float) -> np.ndarray:
        """The dense Hessian over ``w`` = z[index] of kappa^2 phi(S_top(w) / kappa)."""
        values, jacobian = self.saltation.values(w)
        s_top = values.reshape(self.shape, order="F") / kappa
        bottom = np.zeros((1, self.shape[1]))
        bottom[0, -1] = 1.0 / kappa
        directions = jacobian / kappa                                  # d vec(S_top / kappa) / dw
        gauss = kappa**2 * schatten_hessian_in_directions(s_top, bottom, self.p, directions)
        weights = kappa * schatten_gradient_numeric(s_top, bottom, self.p).ravel(order="F")
        return gauss + self.saltation.curvature(w, weights)

    # CasADi's buffer interface: numpy reads the inputs and writes the 266 k nonzeros in place
    # (building a DM from them cost 25 ms an evaluation)
    def has_eval_buffer(self):
        return True

    def eval_buffer(self, arg, res):
        z = np.frombuffer(arg[0], dtype=np.float64)
        kappa, factor = (float(np.frombuffer(buffer, dtype=np.float64)[0]) for buffer in arg[1:3])
        out = np.frombuffer(res[0], dtype=np.float64)
        if factor == 0.0:
            out[:] = 0.0
            return 0
        # numpy's OpenBLAS with two threads made the callback 2x slower inside IPOPT (0.12-0.14 s against
        # 0.05-0.08 s an evaluation at load 3.3-3.9): its blocks are too small to share
        with single_threaded("numpy"):
            block = self.hessian_block(z[self.index], kappa)
        np.multiply(block.ravel()[self._pick_flat], factor, out=out)
        return 0
