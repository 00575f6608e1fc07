"""Event-based update of the outputs: step-to-step stabilisation of an orbit the outputs alone leave unstable.

A gait of a 3D point-foot biped is underactuated by three (the base turns freely about the stance point), and its
periodic orbit is in general unstable in the lateral plane however well the joints track it. The literature's remedy
(Hamed and Grizzle's event-based control; the foot-placement updates of Cassie's HZD controllers) updates the
outputs once a step, from the state measured early in it: ``alpha_{k+1} = alpha* + delta (x) c``, with
``delta = K (x_k - x*)`` per joint and ``c`` fixed Bernstein coefficients, so the correction ``delta * s(sigma)``
grows over the rest of the step, from nothing (value and slope) where it is measured to ``delta`` at the next
footstrike: ``s(sigma) = 3 sigma^2 - 2 sigma^3``, ``sigma = (tau - phase) / (1 - phase)``. The state is measured
at ``phase`` (a fraction of the step after the footstrike), not at the footstrike itself: a simulated or real
impact takes a few milliseconds, and the velocities measured inside it are neither the pre- nor the post-impact
ones.

:class:`StepFeedback` holds ``K``, the measured coordinates and their reference ``x*`` (the orbit's post-impact
state, the gait's frame); the controller (:class:`hzd_core.control.controller.HzdController`) applies it at every
footstrike. The gain comes from the step-to-step map linearised about the orbit
(:func:`hzd_core.flat_foot.stabilisation.design_step_feedback`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def smoothstep(tau: float) -> tuple[float, float]:
    """``s(tau) = 3 tau^2 - 2 tau^3`` clipped to [0, 1], and ``ds/dtau``."""
    if tau <= 0.0:
        return 0.0, 0.0
    if tau >= 1.0:
        return 1.0, 0.0
    return tau * tau * (3.0 - 2.0 * tau), 6.0 * tau * (1.0 - tau)


@dataclass(frozen=True)
class StepFeedback:
    """``delta = gain @ (x[measured] - reference)``: joint offsets (actuated order, rad) reached at the end of the
    step, from the post-impact state ``x = [q; dq]`` in the gait's frame."""

    measured: tuple[int, ...]          # indices into [q; dq]
    reference: np.ndarray              # x*[measured], at ``phase``
    gain: np.ndarray                   # m x len(measured)
    phase: float = 0.1                 # where in the step the state is measured (0: at the footstrike)
    limit: float = 0.3                 # rad: the largest offset of one joint (a bad state is not chased further)

    def __post_init__(self):
        reference, gain = np.asarray(self.reference, dtype=float), np.asarray(self.gain, dtype=float)
        if reference.shape != (len(self.measured),) or gain.ndim != 2 or gain.shape[1] != len(self.measured):
            raise ValueError(f"gain {gain.shape} and reference {reference.shape} must match {len(self.measured)} "
                             "measured coordinates")
        if not (np.all(np.isfinite(gain)) and np.all(np.isfinite(reference))):
            raise ValueError("the step feedback's gain and reference must be finite")
        if not 0.0 <= self.phase < 1.0:
            raise ValueError(f"the step feedback's phase must be in [0, 1), got {self.phase}")
        object.__setattr__(self, "reference", reference)
        object.__setattr__(self, "gain", gain)

    def offsets(self, q_gait: np.ndarray, dq_gait: np.ndarray) -> np.ndarray:
        """The joint offsets for the rest of the step, from the state measured at ``phase`` (gait frame)."""
        x = np.concatenate([q_gait, dq_gait])[list(self.measured)]
        return np.clip(self.gain @ (x - self.reference), -self.limit, self.limit)

    def share(self, tau: float) -> tuple[float, float]:
        """How much of the offsets is applied at phase ``tau``, and its tau-derivative."""
        span = 1.0 - self.phase
        value, slope = smoothstep((tau - self.phase) / span)
        return value, slope / span
