"""The impact of a walking step, written once for every robot (the hybrid-tools pattern): each guard
travels with its gradient, each reset map with its Jacobian, and the saltation matrix is built from
those four ingredients (:mod:`hzd_core.saltation`).

* :class:`PlasticImpact`: a contact that lands and sticks (paper eq. 5),
  ``[M, -J^T; J, 0] [dq+; Lambda] = [M dq-; 0]``, before any relabelling. The explicit solution
  (:meth:`~PlasticImpact.post_impact`, for the reset map and the simulators) and the implicit residual
  ``G(q, dq-; dq+, Lambda) = 0`` with its state Jacobian (:attr:`~PlasticImpact.residual`, for the NLPs,
  which impose the impact without a matrix inverse) come from the same mass matrix and contact Jacobian.
* :class:`Guard` (``h(x)``, ``J_h``) and :class:`ResetMap` (``Delta(x)``, ``J_Delta`` by AD of the same
  expression), bundled by :class:`ImpactEvent`, whose :meth:`~ImpactEvent.saltation` is the numeric one.
* :func:`lifted_reset_jacobian`: ``J_Delta`` from a lifted impact Jacobian ``d(dq+, Lambda)/d(q-, dq-)``
  (the NLPs' exact form) and :func:`guard_state_gradient`: ``J_h`` of a guard on positions.

Every function takes CasADi expressions (SX or MX, the zero blocks follow the type) and every
``casadi.Function`` here evaluates on numpy arrays: the numeric and the symbolic form are one definition.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import casadi as ca
import numpy as np

from hzd_core.saltation import SaltationTerms, saltation_top


def _zeros(like, rows: int, cols: int):
    """A zero block of the expression type of ``like`` (MX: structurally empty, SX: dense zeros, as CasADi's
    own examples build KKT matrices)."""
    return ca.MX(rows, cols) if isinstance(like, ca.MX) else ca.SX.zeros(rows, cols)


def contact_kkt(mass_matrix, contact_jacobian):
    """``[M, -J^T; J, 0]``: the matrix of the plastic impact (and of any velocity-level contact projection)."""
    size = contact_jacobian.shape[0]
    return ca.vertcat(ca.horzcat(mass_matrix, -contact_jacobian.T),
                      ca.horzcat(contact_jacobian, _zeros(mass_matrix, size, size)))


class PlasticImpact:
    """The plastic impact of one contact: ``mass_matrix(q)`` (n x n) and ``contact_jacobian(q)`` (c x n),
    CasADi Functions of the robot model. Immutable; each of its Functions is built once, when first used
    (an explicit SX solve of the exoskeleton's 24 x 24 system is costly, and the NLP needs only the residual)."""

    def __init__(self, mass_matrix: ca.Function, contact_jacobian: ca.Function, *, name: str = "impact"):
        self.mass_matrix, self.contact_jacobian, self.name = mass_matrix, contact_jacobian, name
        self.n, self.contacts = mass_matrix.size1_out(0), contact_jacobian.size1_out(0)

    @cached_property
    def residual(self) -> ca.Function:
        """(q, dq-, dq+, Lambda) -> (G, dG/d(q, dq-)): the impact as the NLPs impose it, without an inverse."""
        q, dq_minus = ca.SX.sym("q", self.n), ca.SX.sym("dq_minus", self.n)
        dq_plus, impulse = ca.SX.sym("dq_plus", self.n), ca.SX.sym("impulse", self.contacts)
        mass, jacobian = self.mass_matrix(q), self.contact_jacobian(q)
        residual = ca.vertcat(mass @ (dq_plus - dq_minus) - jacobian.T @ impulse, jacobian @ dq_plus)
        return ca.Function(f"{self.name}_residual", [q, dq_minus, dq_plus, impulse],
                           [residual, ca.jacobian(residual, ca.vertcat(q, dq_minus))])

    @cached_property
    def kkt(self) -> ca.Function:
        """q -> [M, -J^T; J, 0]."""
        q = ca.SX.sym("q", self.n)
        return ca.Function(f"{self.name}_kkt", [q], [contact_kkt(self.mass_matrix(q), self.contact_jacobian(q))])

    @cached_property
    def function(self) -> ca.Function:
        """(q, dq-) -> (dq+, Lambda), numerically or on SX."""
        q, dq_minus = ca.SX.sym("q", self.n), ca.SX.sym("dq_minus", self.n)
        return ca.Function(self.name, [q, dq_minus], list(self.post_impact(q, dq_minus)),
                           ["q", "dq_minus"], ["dq_plus", "impulse"])

    def post_impact(self, q, dq_minus):
        """``(dq+, Lambda)`` as expressions of ``(q, dq-)`` (SX or MX: MX keeps the linear solve one node)."""
        mass = self.mass_matrix(q)
        solution = ca.solve(contact_kkt(mass, self.contact_jacobian(q)),
                            ca.vertcat(mass @ dq_minus, _zeros(mass, self.contacts, 1)))
        return solution[:self.n], solution[self.n:]

    def impulse(self, q, dq_minus) -> np.ndarray:
        """The impulse at a numeric pre-impact state (numpy linear solve: the value a guess starts from)."""
        kkt = np.array(self.kkt(q))
        rhs = np.concatenate([kkt[:self.n, :self.n] @ np.asarray(dq_minus, dtype=float), np.zeros(self.contacts)])
        return np.linalg.solve(kkt, rhs)[self.n:]


@dataclass(frozen=True)
class Guard:
    """``h(x)``, crossed from above at impact, with its gradient ``J_h = dh/dx``."""

    value: ca.Function       # x -> h
    gradient: ca.Function    # x -> J_h

    @classmethod
    def from_expression(cls, x, height) -> Guard:
        return cls(ca.Function("guard", [x], [height], ["x"], ["h"]),
                   ca.Function("guard_gradient", [x], [ca.gradient(height, x)], ["x"], ["J_h"]))


@dataclass(frozen=True)
class ResetMap:
    """``x+ = Delta(x-)`` with its exact Jacobian ``J_Delta``, by AD of the same expression."""

    map: ca.Function         # x- -> x+
    jacobian: ca.Function    # x- -> J_Delta

    @classmethod
    def from_expression(cls, x, x_plus) -> ResetMap:
        return cls(ca.Function("reset", [x], [x_plus], ["x_minus"], ["x_plus"]),
                   ca.Function("reset_jacobian", [x], [ca.jacobian(x_plus, x)], ["x_minus"], ["J_delta"]))

    def apply(self, x_minus) -> np.ndarray:
        return np.array(self.map(x_minus)).ravel()


@dataclass(frozen=True)
class ImpactEvent:
    """One impact of a hybrid model: the guard, the reset map and the plastic impact inside it."""

    guard: Guard
    reset: ResetMap
    impact: PlasticImpact

    def saltation(self, x_minus, F_minus, F_plus) -> SaltationTerms:
        """The saltation terms at a numeric pre-impact state (refuses a grazing impact)."""
        return SaltationTerms.compute(np.array(self.reset.jacobian(x_minus)), np.array(self.guard.gradient(x_minus)),
                                      F_minus, F_plus)


def lifted_reset_jacobian(position_reset_jacobian, relabel, impact_jacobian):
    """``J_Delta = [[d q+/d q-, 0], [R d dq+/d(q-, dq-)]]`` from the impact Jacobian ``d(dq+, Lambda)/d(q-, dq-)``.

    The positions' reset does not depend on the velocities; the velocities' is the relabelled impact."""
    n = position_reset_jacobian.shape[0]
    return ca.vertcat(ca.horzcat(position_reset_jacobian, _zeros(position_reset_jacobian, n, n)),
                      ca.DM(relabel) @ impact_jacobian[:n, :])


def guard_state_gradient(height, q):
    """``J_h`` over ``x = (q, dq)`` of a guard that depends on the positions only."""
    return ca.vertcat(ca.gradient(height, q), _zeros(q, q.shape[0], 1))


def lifted_saltation_top(*, position_reset, guard_height, relabel, q_minus, F_minus, F_plus, impact_jacobian,
                         rate_floor: float | None = None):
    """``[S, S_g]`` at the pre-impact node of a gait NLP, from its lifted impact Jacobian.

    ``position_reset(q)`` is the reset of the positions, ``guard_height(q)`` the guard, both expressions of
    ``q``; ``F-`` / ``F+`` the trajectory's own ``(dq, ddq)`` at its last / first node.
    """
    J_delta = lifted_reset_jacobian(ca.jacobian(position_reset(q_minus), q_minus), relabel, impact_jacobian)
    J_h = guard_state_gradient(guard_height(q_minus), q_minus)
    return saltation_top(J_delta, J_h, F_minus, F_plus, rate_floor=rate_floor)
