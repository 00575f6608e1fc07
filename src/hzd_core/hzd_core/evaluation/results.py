"""What an evaluation run produces: perturbations in, per-step records and a result out.

Everything here is plain data (no engine, no controller), so results can be pickled across
processes and written to YAML/JSON by :meth:`EvaluationResult.summary`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

TIME_CAP = "time cap"      # failure text of a run stopped by the time cap (still standing)


@dataclass(frozen=True)
class Perturbation:
    """An instantaneous push: a change of the base velocity (dx, dz, dpitch) during one step.

    It is applied ``phase_delay`` nominal step durations after the footstrike that starts step
    ``at_step`` (step 0 is the first step). In the exact hybrid model the pushed velocity is
    projected onto the stance constraint (the pinned foot absorbs what it must, as a plastic impulse).
    """

    at_step: int = 5
    base_velocity: tuple[float, float, float] = (0.3, 0.0, 0.0)
    phase_delay: float = 0.3

    def __post_init__(self):
        if self.at_step < 0:
            raise ValueError(f"at_step must be >= 0, got {self.at_step}")
        if len(self.base_velocity) != 3 or not all(math.isfinite(v) for v in self.base_velocity):
            raise ValueError(f"base_velocity must be 3 finite numbers (dx, dz, dpitch), got {self.base_velocity}")
        if not 0.0 <= self.phase_delay < 1.0:
            raise ValueError(f"phase_delay must be in [0, 1), got {self.phase_delay}")

    @classmethod
    def parse(cls, text: str) -> Perturbation:
        """``push:DX[:DZ[:DPITCH]]@STEP`` (m/s, m/s, rad/s), e.g. ``push:0.3@5``."""
        body, _, at = text.strip().lower().partition("@")
        fields = body.split(":")
        if fields[0] != "push" or not 2 <= len(fields) <= 4 or not at:
            raise ValueError(f"bad perturbation {text!r}: expected push:DX[:DZ[:DPITCH]]@STEP")
        try:
            values = [float(v) for v in fields[1:]] + [0.0] * (4 - len(fields))
            return cls(at_step=int(at), base_velocity=tuple(values))
        except ValueError as error:
            raise ValueError(f"bad perturbation {text!r}: {error}") from None

    @property
    def spec(self) -> str:
        dx, dz, dpitch = self.base_velocity
        return f"push:{dx:g}:{dz:g}:{dpitch:g}@{self.at_step}"


@dataclass
class StepRecord:
    """One step, from a footstrike to the next (the first step starts at t = 0)."""

    index: int
    start_time: float
    duration: float
    torque_squared: float            # int ||u||^2 dt over the step, N^2 m^2 s
    post_impact: tuple[float, float]  # (p_hip, dp_hip) at the step's first tick
    samples: np.ndarray              # (k, 2): (p_hip, dp_hip) along the step, gait frame
    impact_phase: float = float("nan")  # phase tau at the footstrike that ended the step


@dataclass
class EvaluationResult:
    """One closed-loop run. ``steps`` counts completed steps (footstrikes the controller registered)."""

    gait_name: str
    engine: str
    terrain: str
    perturbation: str | None
    walked: bool                     # reached the requested steps without failing
    steps: int
    time_to_failure: float | None    # s of simulated time until the failure; None when it walked
    failure: str                     # why it failed ("" when it walked)
    sim_time: float
    torque_squared_per_step: float   # mean over completed steps of int ||u||^2 dt, N^2 m^2 s
    records: list[StepRecord] = field(default_factory=list)
    deviation: list[float] = field(default_factory=list)   # |dp_hip+ - reference| per step, m/s
    convergence_factor: float | None = None    # per-step contraction of the deviation after the push
    steps_to_converge: int | None = None       # steps after the push until deviation < 10 % of its peak
    wall_time: float = 0.0
    ticks: int = 0

    @property
    def reached_time_cap(self) -> bool:
        """Stopped by the time cap while still walking (not a fall)."""
        return self.failure.startswith(TIME_CAP)

    @property
    def zero_dynamics(self) -> list[np.ndarray]:
        """(p_hip, dp_hip) samples, one array per step."""
        return [record.samples for record in self.records]

    def summary(self) -> dict:
        """Plain numbers (for tables, JSON and YAML): everything but the samples."""
        return {
            "gait": self.gait_name, "engine": self.engine, "terrain": self.terrain,
            "perturbation": self.perturbation, "walked": self.walked, "steps": self.steps,
            "time_to_failure": self.time_to_failure, "failure": self.failure, "sim_time": round(self.sim_time, 4),
            "torque_squared_per_step": _round(self.torque_squared_per_step),
            "convergence_factor": _round(self.convergence_factor),
            "steps_to_converge": self.steps_to_converge,
            "wall_time": round(self.wall_time, 3), "ticks": self.ticks,
        }


def table_cell(value, digits: int = 3) -> str:
    """A number for a Markdown table: ``digits`` significant digits, "-" for None, NaN and inf."""
    if value is None:
        return "-"
    if isinstance(value, float):
        return f"{value:.{digits}g}" if math.isfinite(value) else "-"
    return str(value)


def _round(value, digits: int = 6):
    if value is None or not math.isfinite(value):
        return None
    return float(f"{value:.{digits}g}")


def convergence_measures(post_impact_velocity: list[float], *, push_step: int | None, reference: float):
    """Deviation of the post-impact hip velocity from ``reference`` per step, and how it decays.

    Returns ``(deviation, factor, steps_to_converge)``. ``factor`` is exp(slope) of a least-squares fit
    of log(deviation) over the steps from the peak after the push on (< 1: the zero dynamics return
    to the orbit, the smaller the faster); steps whose deviation is below a 1e-4 m/s floor are left out.
    """
    deviation = [abs(v - reference) for v in post_impact_velocity]
    if push_step is None or push_step + 1 >= len(deviation):
        return deviation, None, None
    after = np.asarray(deviation[push_step + 1:])
    peak = int(np.argmax(after))
    tail = after[peak:]
    steps_to_converge = None
    below = np.nonzero(tail < 0.1 * tail[0])[0]
    if below.size:
        steps_to_converge = int(peak + below[0] + 1)
    usable = tail > 1e-4
    if usable.sum() < 3:
        return deviation, (0.0 if steps_to_converge is not None else None), steps_to_converge
    k = np.arange(tail.size)[usable]
    slope = np.polyfit(k, np.log(tail[usable]), 1)[0]
    return deviation, float(math.exp(slope)), steps_to_converge
