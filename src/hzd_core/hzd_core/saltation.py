"""Saltation matrices of an impact (paper Sec. III, Payne et al. for the guard term): one formula for
numpy arrays and CasADi expressions, one grazing policy.

    S   = J_Delta + (F+ - J_Delta F-) J_h^T / (J_h^T F-)
    S_g = (J_Delta F- - F+) / (J_h^T F-)
    S_e = [[S, S_g], [0, 1]]

``J_h^T F-`` is the guard's time derivative at impact. Where it is near zero the flow grazes the guard
and no saltation matrix exists; the policy is to refuse such an impact:

* numerically (:func:`extended_saltation`, :meth:`hzd_core.impact.ImpactEvent.saltation`) by raising
  :class:`GrazingImpactError` when ``|J_h^T F-| <= GRAZING_TOLERANCE |J_h| |F-|``;
* inside an NLP (:func:`saltation_top`), where an expression cannot raise, by a constraint that keeps
  the crossing transversal (both gait NLPs bound the swing foot's landing speed, which is ``-J_h^T F-``,
  below ``-MIN_IMPACT_SPEED``). Only values computed on an initial guess, where no constraint holds
  yet, floor the rate at ``rate_floor`` so that the guess's lifted saltation stays finite.

The ingredients (``J_Delta`` by AD of the reset map, ``J_h`` the guard gradient) travel with the impact:
:class:`hzd_core.impact.ImpactEvent`.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

GRAZING_TOLERANCE = 1e-9      # |J_h^T F-| relative to |J_h| |F-| below which an impact grazes


class GrazingImpactError(ValueError):
    """The flow meets the guard tangentially (J_h^T F- ~ 0): no saltation matrix exists."""


def _saltation_blocks(J_delta, J_h, F_minus, F_plus, rate, outer):
    """(S, S_g) given the guard rate ``J_h^T F-``: the one definition of the formula (numpy or CasADi)."""
    jump = J_delta @ F_minus - F_plus
    return J_delta - outer(jump, J_h) / rate, jump / rate


def extended_saltation(J_delta, J_h, F_minus, F_plus, *, grazing_tolerance: float = GRAZING_TOLERANCE):
    """Return ``(S, S_g, S_e)`` as numpy arrays; refuses a grazing impact (:class:`GrazingImpactError`)."""
    J_delta = np.asarray(J_delta, dtype=float)
    J_h = np.asarray(J_h, dtype=float).ravel()
    F_minus = np.asarray(F_minus, dtype=float).ravel()
    F_plus = np.asarray(F_plus, dtype=float).ravel()
    dimension = J_delta.shape[0]
    if J_delta.shape != (dimension, dimension) or not (J_h.size == F_minus.size == F_plus.size == dimension):
        raise ValueError(f"shapes do not match: J_delta {J_delta.shape}, J_h {J_h.shape}, "
                         f"F- {F_minus.shape}, F+ {F_plus.shape}")
    normal_rate = float(J_h @ F_minus)
    scale = np.linalg.norm(J_h) * np.linalg.norm(F_minus)
    if not np.isfinite(normal_rate) or abs(normal_rate) <= grazing_tolerance * max(scale, 1e-300):
        raise GrazingImpactError(
            f"grazing impact: J_h^T F- = {normal_rate:.3e} (|J_h| |F-| = {scale:.3e}); the flow does not cross "
            "the guard transversally, so the saltation matrix is undefined")
    S, S_g = _saltation_blocks(J_delta, J_h, F_minus, F_plus, normal_rate, np.outer)
    S_e = np.zeros((dimension + 1, dimension + 1))
    S_e[:dimension, :dimension] = S
    S_e[:dimension, dimension] = S_g
    S_e[dimension, dimension] = 1.0
    return S, S_g, S_e


def saltation_top(J_delta, J_h, F_minus, F_plus, *, rate_floor: float | None = None):
    """``[S, S_g]``, the top rows of ``S_e``, as a CasADi expression (column vectors ``J_h``, ``F-``, ``F+``).

    The NLP that minimises it must constrain ``J_h^T F-`` away from zero (the grazing policy above);
    ``rate_floor`` (for values on an initial guess only) replaces a smaller ``|J_h^T F-|`` by it.
    """
    rate = ca.dot(J_h, F_minus)
    if rate_floor is not None:
        rate = ca.if_else(ca.fabs(rate) < rate_floor, ca.sign(rate + 1e-12) * rate_floor, rate)
    S, S_g = _saltation_blocks(J_delta, J_h, F_minus, F_plus, rate, lambda jump, normal: jump @ normal.T)
    return ca.horzcat(S, S_g)


def largest_singular_value(matrix) -> float:
    return float(np.linalg.svd(np.asarray(matrix, dtype=float), compute_uv=False)[0])


def schatten_norm(matrix, p: int) -> float:
    """(trace((M^T M)^p))^(1/(2p)): the Schatten-2p norm, a smooth upper bound of sigma_max."""
    singular = np.linalg.svd(np.asarray(matrix, dtype=float), compute_uv=False)
    top = singular[0]
    return float(top * np.sum((singular / top) ** (2 * p)) ** (1.0 / (2 * p)))


@dataclass(frozen=True)
class SaltationTerms:
    J_delta: np.ndarray
    J_h: np.ndarray
    F_minus: np.ndarray
    F_plus: np.ndarray
    S: np.ndarray
    S_g: np.ndarray
    S_e: np.ndarray

    @classmethod
    def compute(cls, J_delta, J_h, F_minus, F_plus) -> SaltationTerms:
        """The terms from the four ingredients (numpy; refuses a grazing impact)."""
        J_delta = np.asarray(J_delta, dtype=float)
        J_h, F_minus, F_plus = (np.asarray(v, dtype=float).ravel() for v in (J_h, F_minus, F_plus))
        return cls(J_delta, J_h, F_minus, F_plus, *extended_saltation(J_delta, J_h, F_minus, F_plus))

    @property
    def norm(self) -> float:
        """||S_e||_2, the largest singular value."""
        return largest_singular_value(self.S_e)
