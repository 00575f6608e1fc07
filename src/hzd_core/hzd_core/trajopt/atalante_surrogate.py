"""The Schatten surrogate of sigma_max(S_e)^2 for the 37 x 37 Atalante saltation matrix, and its exact Hessian.

Same surrogate as AMBER's (:mod:`hzd_core.trajopt.schatten`): ``phi = trace((S^T S)^p)^(1/p)``
with ``S = [S_top; e_last^T / kappa]`` and only ``S_top`` variable.

Why a numeric Hessian, and why not lifted: ``S_top`` has 36 x 37 = 1332 entries. Lifting them
(and, on top, the Gram matrix) as NLP variables made the objective's Hessian a dense block over
those variables, and MUMPS factorised a dense front of ~2000 rows in every IPOPT iteration:
2.2 s an iteration, 270 s a gait. ``S_top`` is a function of only ~740 decision variables ``w``
(the pre-/post-impact node states and the dq+ rows of the lifted impact Jacobian), so the NLP
keeps ``S_top(w)`` as an expression and :class:`SaltationSurrogateHessian` returns the exact
Hessian of ``kappa^2 phi(S_top(w) / kappa)`` over ``w`` by the chain rule,

    H_w = J^T H_phi J + sum_ij (d phi / d S_ij) d^2 S_ij / dw^2,     J = d vec(S_top) / dw,

with ``J^T H_phi J`` computed in the directions ``J`` (:func:`schatten_hessian_in_directions`,
never forming the 1332 x 1332 ``H_phi``) and the second term by CasADi AD of the scalar
``<G, S_top(w)>`` for the numeric weights ``G``. The KKT matrix then has a dense ~740 block
instead: ~0.2 s an iteration.
"""

from __future__ import annotations

import casadi as ca
import numpy as np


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


def schatten_hessian_in_directions(s_top: np.ndarray, s_bottom: np.ndarray, p: int,
                                   directions: np.ndarray) -> np.ndarray:
    """``D^T H_phi D`` for the columns of ``directions`` (each a column-major vec of an S_top perturbation).

    With ``A = S^T S = V diag(lam) V^T``, ``g = trace(A^p)`` and ``dA[E] = E^T S + S^T E``
    (E: zero bottom row),

        d^2 g [E, F] = 2p <E A^(p-1), F> + p sum_{r=0}^{p-2} <A^r dA[E] A^(p-2-r), dA[F]>
                     = 2p sum_rj lam_j^(p-1) Et_rj Ft_rj + p sum_ij Gamma_ij dAt[E]_ij dAt[F]_ij,

    in the eigenbasis (``Et = E V``, ``dAt = V^T dA V``, ``Gamma_ij = sum_r lam_i^r lam_j^(p-2-r) >= 0``),
    so ``d^2 g = F F^T`` for one weighted feature matrix F: a single BLAS product, no 1332 x 1332
    matrix. ``phi = g^(1/p)``: ``d^2 phi = (1/p) g^(1/p-1) d^2 g + (1/p)(1/p - 1) g^(1/p-2) dg dg^T``.
    """
    rows, cols = s_top.shape
    count = directions.shape[1]
    full = np.vstack([s_top, s_bottom])
    lam, basis = np.linalg.eigh(full.T @ full)
    lam = np.maximum(lam, 0.0)                                   # A is PSD; clip round-off
    g = float(np.sum(lam**p))
    # Et_k = E_k V as (count, rows, cols); vec(E) is column-major: directions[c * rows + r] = E[r, c]
    rotated = np.tensordot(directions.reshape(cols, rows, count), basis, axes=([0], [0])).transpose(1, 0, 2)
    half = np.swapaxes(rotated, 1, 2) @ (s_top @ basis)          # Et^T (S V): (count, cols, cols)
    gram_change = half + np.swapaxes(half, 1, 2)                 # V^T dA[E] V
    dg = p * np.einsum("kjj,j->k", gram_change, lam ** (p - 1))
    gamma = sum(np.outer(lam**r, lam ** (p - 2 - r)) for r in range(p - 1))
    upper_rows, upper_cols = np.triu_indices(cols)
    symmetric_weight = np.where(upper_rows == upper_cols, 1.0, 2.0)   # each off-diagonal pair counted twice
    features = np.hstack([
        (rotated * np.sqrt(2 * p * lam ** (p - 1))).reshape(count, -1),
        gram_change[:, upper_rows, upper_cols] * np.sqrt(p * gamma[upper_rows, upper_cols] * symmetric_weight)])
    d2g = features @ features.T
    return (1.0 / p) * g ** (1.0 / p - 1) * d2g + (1.0 / p) * (1.0 / p - 1) * g ** (1.0 / p - 2) * np.outer(dg, dg)


class _DenseOutputs:
    """Call a CasADi Function on numpy vectors through its buffers; outputs as dense numpy arrays.

    (Converting the DM outputs -- a 1332 x 729 Jacobian, a 729 x 729 Hessian -- to numpy took
    ~80 ms an evaluation; the buffers plus a precomputed scatter take a few.)
    """

    def __init__(self, function: ca.Function):
        self.function = function
        self._buffer, self._evaluate = function.buffer()
        self._outputs = []
        for i in range(function.n_out()):
            sparsity = function.sparsity_out(i)
            nonzeros = np.zeros(sparsity.nnz())
            self._buffer.set_res(i, memoryview(nonzeros))
            rows, cols = sparsity.get_triplet()
            flat = np.array(rows, dtype=int) + sparsity.size1() * np.array(cols, dtype=int)   # column-major
            self._outputs.append((nonzeros, flat, sparsity.shape))

    def __call__(self, *args) -> list[np.ndarray]:
        inputs = [np.ascontiguousarray(a, dtype=np.float64) for a in args]    # kept alive during the call
        for i, value in enumerate(inputs):
            self._buffer.set_arg(i, memoryview(value))
        self._evaluate()
        results = []
        for nonzeros, flat, shape in self._outputs:
            dense = np.zeros(shape[0] * shape[1])
            dense[flat] = nonzeros
            results.append(dense.reshape(shape, order="F"))
        return results


class SaltationSurrogateHessian(ca.Callback):
    """(z, kappa, factor) -> upper triangle of factor * Hessian_z of kappa^2 phi(S_top(z) / kappa).

    ``saltation`` is the SX Function ``w -> vec(S_top)`` of the entries ``w = z[index]`` (sorted) that
    S_top depends on; only they get Hessian entries, a dense block over them. ``size``: len(z).
    """

    def __init__(self, size: int, index, saltation: ca.Function, shape, p: int,
                 name: str = "saltation_surrogate_hessian"):
        ca.Callback.__init__(self)
        self.p = int(p)
        self.size = int(size)
        self.shape = tuple(shape)
        self.index = np.asarray(index, dtype=int)
        w = ca.SX.sym("w", self.index.size)
        s_w = saltation(w)
        self._values = _DenseOutputs(ca.Function("saltation_and_jacobian", [w], [s_w, ca.jacobian(s_w, w)]))
        weights = ca.SX.sym("G", s_w.shape[0])
        self._curvature = _DenseOutputs(ca.Function("saltation_curvature", [w, weights],
                                                    [ca.hessian(ca.dot(weights, s_w), w)[0]]))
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
        values, jacobian = self._values(w)
        s_top = values.reshape(self.shape, order="F") / kappa
        bottom = np.zeros((1, self.shape[1]))
        bottom[0, -1] = 1.0 / kappa
        directions = jacobian / kappa                                  # d vec(S_top / kappa) / dw
        gauss = kappa**2 * schatten_hessian_in_directions(s_top, bottom, self.p, directions)
        weights = kappa * schatten_gradient_numeric(s_top, bottom, self.p).ravel(order="F")
        return gauss + self._curvature(w, weights)[0]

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
        block = self.hessian_block(z[self.index], kappa)
        np.multiply(block.ravel()[self._pick_flat], factor, out=out)
        return 0
