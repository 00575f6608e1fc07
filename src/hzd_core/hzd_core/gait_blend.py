"""Gaits for a commanded forward speed: interpolation in a library of gaits over speed, and the command rules.

:class:`SpeedGaits` holds checked gaits of one robot at increasing speeds (from
:func:`hzd_core.trajopt.speed_library.load_speed_gaits`). The gait for a speed between two of them is their
convex combination at the speed's fraction of the interval: Bezier coefficients, step duration, phase range,
post-impact state and the trajectory's nodes (times, q, dq, ddq and the feed-forward torque), each blended
with the same weight. A blend is not a solution of the NLP (the dynamics are not linear in the gait), so it
carries only what still holds of it: no contact forces, output gains or saltation norm, the figures that
would claim otherwise. What is checked is what applies to it (:mod:`hzd_core.gait_consistency`): the
post-impact state is the first node, the step lasts as long as its nodes, and the Bezier outputs reproduce
the actuated joints at the nodes within the planner's output tolerance (3e-3 rad; the midpoint of AMBER's
entries 0.05 m/s apart is off by 2-6e-4 rad, and its 0.3 m/s gait, another kind of gait, by 4.7e-3 rad from
the 0.35 m/s one, which is why the library leaves it out). Neighbours that disagree in anything but numbers
(robot, coordinates, degree, phase coefficients) are refused.

:class:`SpeedCommand` keeps the latest valid command: finite, forward speed only (other components ignored,
counted), clamped to what the library covers, counted. :func:`next_speed` is the per-step rate limit.
Standing still is out of scope: zero (or any speed below the library's) walks the slowest gait.
"""

from __future__ import annotations

import math
from bisect import bisect_left
from dataclasses import dataclass, field, replace

import numpy as np

from hzd_core.gait import Gait
from hzd_core.gait_consistency import check_self_consistency

SAME_SPEED = 1e-9                   # m/s: a speed at an entry's is that entry
BLENDED_ARRAYS = ("t", "q", "dq", "ddq", "u")
REQUIRED_FIGURES = ("post_impact", "step_duration", "output_error")
DROPPED_METRICS = ("output_gains", "saltation_norm")       # would be checked against figures a blend lacks


class SpeedGaitError(ValueError):
    """Gaits that cannot be interpolated, or a blend that fails its checks; the message says which."""


def gait_speed(gait: Gait) -> float:
    """The gait's forward speed: its speed target, else its step length over its duration (planner metrics)."""
    targets = gait.targets if isinstance(gait.targets, dict) else {}
    if isinstance(targets.get("speed"), (int, float)):
        return float(targets["speed"])
    metrics = gait.metrics if isinstance(gait.metrics, dict) else {}
    if isinstance(metrics.get("mean_speed"), (int, float)):
        return float(metrics["mean_speed"])
    raise SpeedGaitError("the gait records neither a speed target nor a mean speed")


def interpolate_gaits(slow: Gait, fast: Gait, weight: float, speed: float) -> Gait:
    """``(1 - weight) slow + weight fast`` (see the module docstring), checked; SpeedGaitError if refused."""
    if not 0.0 <= weight <= 1.0:
        raise SpeedGaitError(f"interpolation weight {weight} is outside [0, 1]")
    _check_compatible(slow, fast)

    def mix(a, b):
        return (1.0 - weight) * np.asarray(a, dtype=float) + weight * np.asarray(b, dtype=float)

    theta = mix(slow.phase["range"], fast.phase["range"])
    metrics = {key: value for key, value in slow.metrics.items() if key not in DROPPED_METRICS}
    speeds = [gait_speed(slow), gait_speed(fast)]
    metrics.update(interpolated_from=speeds, interpolation_weight=float(weight), mean_speed=float(speed))
    gait = replace(
        slow, alpha=mix(slow.alpha, fast.alpha), step_duration=float(mix(slow.step_duration, fast.step_duration)),
        phase={**slow.phase, "range": [float(theta[0]), float(theta[1])]},
        post_impact_q=mix(slow.post_impact_q, fast.post_impact_q),
        post_impact_dq=mix(slow.post_impact_dq, fast.post_impact_dq),
        trajectory={key: mix(slow.trajectory[key], fast.trajectory[key]) for key in BLENDED_ARRAYS},
        metrics=metrics, targets={**slow.targets, "speed": float(speed)})
    try:
        check_self_consistency(gait, required=REQUIRED_FIGURES)
    except ValueError as error:
        raise SpeedGaitError(f"the blend of the {speeds[0]:g} and {speeds[1]:g} m/s gaits at {speed:g} m/s "
                             f"is refused: {error}") from None
    return gait


def _check_compatible(a: Gait, b: Gait) -> None:
    same = {"robot": (a.robot, b.robot), "coordinates": (list(a.coordinates), list(b.coordinates)),
            "actuated": (list(a.actuated), list(b.actuated)), "outputs": (list(a.outputs), list(b.outputs)),
            "bezier degree": (a.bezier_degree, b.bezier_degree), "phase type": (a.phase["type"], b.phase["type"]),
            "model": (a.planned_model_digest(), b.planned_model_digest()),
            "contact": (dict(a.contact), dict(b.contact))}
    different = [name for name, (x, y) in same.items() if x != y]
    if a.phase["type"] == "state_linear" and not np.array_equal(a.phase["coefficients"], b.phase["coefficients"]):
        different.append("phase coefficients")
    if not np.array_equal(a.relabel, b.relabel):
        different.append("relabel")
    for key in BLENDED_ARRAYS:
        if key not in a.trajectory or key not in b.trajectory or \
                np.shape(a.trajectory[key]) != np.shape(b.trajectory[key]):
            different.append(f"trajectory {key}")
    if different:
        raise SpeedGaitError(f"gaits that differ in {', '.join(different)} cannot be interpolated")


@dataclass(frozen=True)
class SpeedGaits:
    """Checked gaits at strictly increasing speeds; :meth:`gait_for` gives the gait of any covered speed."""

    speeds: tuple[float, ...]
    gaits: tuple[Gait, ...]

    @classmethod
    def from_gaits(cls, gaits) -> SpeedGaits:
        ordered = sorted(gaits, key=gait_speed)
        speeds = tuple(gait_speed(gait) for gait in ordered)
        if not ordered:
            raise SpeedGaitError("no gaits")
        if any(b - a <= SAME_SPEED for a, b in zip(speeds, speeds[1:], strict=False)):
            raise SpeedGaitError(f"two gaits for one speed in {speeds}")
        for a, b in zip(ordered, ordered[1:], strict=False):
            _check_compatible(a, b)
        return cls(speeds, tuple(ordered))

    @property
    def low(self) -> float:
        return self.speeds[0]

    @property
    def high(self) -> float:
        return self.speeds[-1]

    @property
    def interval(self) -> float:
        """The widest spacing between neighbouring entries (m/s); 0 for a single gait."""
        return max((b - a for a, b in zip(self.speeds, self.speeds[1:], strict=False)), default=0.0)

    def clamp(self, speed: float) -> float:
        return min(max(float(speed), self.low), self.high)

    def nearest(self, speed: float) -> Gait:
        """The entry nearest ``speed``: what to walk when a blend is refused."""
        return self.gaits[int(np.argmin([abs(v - speed) for v in self.speeds]))]

    def gait_for(self, speed: float) -> Gait:
        """The gait for ``speed`` (clamped to the covered range): an entry's, or the checked blend of the two
        entries around it (SpeedGaitError if refused)."""
        speed = self.clamp(speed)
        i = bisect_left(self.speeds, speed - SAME_SPEED)
        if abs(self.speeds[i] - speed) <= SAME_SPEED:
            return self.gaits[i]
        slow, fast = self.speeds[i - 1], self.speeds[i]
        return interpolate_gaits(self.gaits[i - 1], self.gaits[i], (speed - slow) / (fast - slow), speed)


def next_speed(current: float, target: float, max_change: float) -> float:
    """The speed of the next step: ``target``, or ``max_change`` (m/s per step, > 0) towards it."""
    if not max_change > 0:
        raise ValueError(f"max_change must be positive, got {max_change}")
    return current + max(-max_change, min(max_change, target - current))


@dataclass
class SpeedCommand:
    """The latest valid forward speed command, clamped to ``[low, high]``, and what was done with each one.

    ``offer`` takes one command (the six Twist components): a non-finite component refuses it; nonzero
    components other than linear x are ignored (the command's forward speed is kept); a speed outside the
    range is clamped (zero and below: the slowest gait). The latest kept command wins."""

    low: float
    high: float
    speed: float | None = None          # the clamped speed in force; None before the first valid command
    raw: float | None = None            # what it asked for
    counts: dict = field(default_factory=lambda: dict.fromkeys(
        ("received", "accepted", "refused_non_finite", "ignored_components", "clamped", "superseded"), 0))

    def offer(self, linear_x: float, others=()) -> str | None:
        """Keep the command, or refuse it; returns a warning to log (throttled by the caller) or None."""
        counts = self.counts
        counts["received"] += 1
        values = [linear_x, *others]
        if not all(isinstance(v, (int, float)) and math.isfinite(v) for v in values):
            counts["refused_non_finite"] += 1
            return f"speed command refused: non-finite component in {values}"
        warning = None
        if any(v != 0.0 for v in others):
            counts["ignored_components"] += 1
            warning = "speed command: only linear.x (forward speed, m/s) is followed; the other components are ignored"
        clamped = min(max(float(linear_x), self.low), self.high)
        if clamped != linear_x:
            counts["clamped"] += 1
        if self.speed is not None and clamped != self.speed:
            counts["superseded"] += 1
        counts["accepted"] += 1
        self.speed, self.raw = clamped, float(linear_x)
        return warning


@dataclass
class SpeedSchedule:
    """Which speed the next step walks: the commanded one, at most ``max_change`` m/s from the speed of the
    gait in force, requested ahead of the footstrike at which it takes over (a newer request replaces a
    pending one). Fed the controller's step count, gait switch count and whether a gait is pending."""

    running: float                      # speed of the gait in force
    max_change: float
    pending: float | None = None        # requested, not yet in force
    took_over_step: int | None = None   # the footstrike at which the latest requested gait took over
    _switches_at_request: int = 0

    def observe(self, steps: int, gait_switches: int, gait_pending: bool) -> bool:
        """Note a pending gait's take-over; True when it happened since the last observation."""
        if self.pending is None or gait_pending or gait_switches <= self._switches_at_request:
            return False
        self.running, self.pending, self.took_over_step = self.pending, None, int(steps)
        return True

    def wanted(self, commanded: float | None) -> float | None:
        """The speed to request now, or None (no command, or it is requested or in force already)."""
        if commanded is None:
            return None
        target = next_speed(self.running, commanded, self.max_change)
        settled = self.pending if self.pending is not None else self.running
        return None if abs(target - settled) <= SAME_SPEED else target

    def requested(self, speed: float, gait_switches: int) -> None:
        self.pending, self._switches_at_request = float(speed), int(gait_switches)
