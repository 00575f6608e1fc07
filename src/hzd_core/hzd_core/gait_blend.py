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

:class:`SpeedSchedule` turns the command into the next step's *reference* (the rate-limited command) and,
with a :class:`SpeedRegulator`, into the speed of the gait to walk: a gait switch leaves the robot on the
old gait's orbit, and the new one attracts it at the zero dynamics' rate (AMBER in MuJoCo keeps about 0.6 of
a step's speed error into the next step), so the gait of the reference alone reaches 5 % of a 0.15 m/s change
only 5-6 steps after the command. The regulator inverts that step-to-step model, measured speed included,
and walks the gait that brings the next step to the reference (a step-to-step speed regulator over the
library, as Da and Grizzle regulate interpolated gait libraries), its correction bounded.
"""

from __future__ import annotations

import math
from bisect import bisect_left
from dataclasses import dataclass, field, replace

import numpy as np

from hzd_core.gait import Gait
from hzd_core.gait_consistency import check_self_consistency

SAME_SPEED = 1e-9                   # m/s: a speed at an entry's is that entry
DEFAULT_MAX_CHANGE = 0.1            # m/s a step: the rate limit's default (the controller's and the studies')
DEFAULT_MAX_CORRECTION = 0.1        # m/s: the regulator's largest correction by default (likewise)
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


def _step_length(gait: Gait) -> float:
    metrics = gait.metrics if isinstance(gait.metrics, dict) else {}
    if not isinstance(metrics.get("step_length"), (int, float)):
        raise SpeedGaitError("a library gait records no step length: step-length commands need one")
    return float(metrics["step_length"])


def interpolate_gaits(slow: Gait, fast: Gait, weight: float, speed: float) -> Gait:
    """``(1 - weight) slow + weight fast`` (see the module docstring), checked; SpeedGaitError if refused."""
    if not 0.0 <= weight <= 1.0:
        raise SpeedGaitError(f"interpolation weight {weight} is outside [0, 1]")
    _check_compatible(slow, fast)

    def mix(a, b):
        return (1.0 - weight) * np.asarray(a, dtype=float) + weight * np.asarray(b, dtype=float)

    phase = dict(slow.phase)
    if "range" in slow.phase:           # a state phase's (theta+, theta-); a time phase has none
        phase["range"] = [float(value) for value in mix(slow.phase["range"], fast.phase["range"])]
    metrics = {key: value for key, value in slow.metrics.items() if key not in DROPPED_METRICS}
    speeds = [gait_speed(slow), gait_speed(fast)]
    metrics.update(interpolated_from=speeds, interpolation_weight=float(weight), mean_speed=float(speed))
    if all(isinstance(gait.metrics.get("step_length"), (int, float)) for gait in (slow, fast)):
        # the blend of the entries' step lengths, which step-length commands are converted by
        metrics["step_length"] = float(mix(slow.metrics["step_length"], fast.metrics["step_length"]))
    gait = replace(
        slow, alpha=mix(slow.alpha, fast.alpha), step_duration=float(mix(slow.step_duration, fast.step_duration)),
        phase=phase,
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
            "wearer": (a.targets.get("subject"), b.targets.get("subject")),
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

    def step_length_range(self) -> tuple[float, float]:
        """The shortest and longest step (m) the library's speeds walk."""
        lengths = [_step_length(gait) for gait in self.gaits]
        return lengths[0], max(lengths)

    def speed_for_step_length(self, length: float) -> float:
        """The slowest covered speed whose step is ``length`` long (m), interpolated between the entries
        around it: a step-length command is a speed command. Lengths outside what the library walks are
        clamped to it; where the step length stops growing with speed (AMBER's above 0.8 m/s) the first
        speed that reaches it is taken. SpeedGaitError where an entry records no step length."""
        lengths = [_step_length(gait) for gait in self.gaits]
        if length <= lengths[0]:
            return self.low
        for (v0, l0), (v1, l1) in zip(zip(self.speeds, lengths, strict=True),
                                      zip(self.speeds[1:], lengths[1:], strict=True), strict=False):
            if l0 < length <= l1:
                return v0 + (v1 - v0) * (length - l0) / (l1 - l0)
        return self.speeds[int(np.argmax(lengths))]

    def with_gait(self, gait: Gait) -> SpeedGaits:
        """The library with ``gait`` (an exact solve for its speed, checked by the caller) as an entry, in place
        of an entry at the same speed: blends around its speed then mix it with its neighbours. Refused
        (SpeedGaitError) unless it is of the library's kind (:func:`_check_compatible`) and its blends with
        each neighbour pass their checks (a planner may converge to another kind of gait, as AMBER's
        continuation did at 0.3 m/s)."""
        speed = gait_speed(gait)
        if not self.low - SAME_SPEED <= speed <= self.high + SAME_SPEED:
            raise SpeedGaitError(f"a {speed:g} m/s gait is outside the library's {self.low:g}-{self.high:g} m/s")
        kept = [(v, g) for v, g in zip(self.speeds, self.gaits, strict=True) if abs(v - speed) > SAME_SPEED]
        slower = [g for v, g in kept if v < speed]
        faster = [g for v, g in kept if v > speed]
        for neighbour in (slower[-1:] + faster[:1]):
            slow, fast = sorted((neighbour, gait), key=gait_speed)
            _check_compatible(slow, fast)
            interpolate_gaits(slow, fast, 0.5, (gait_speed(slow) + gait_speed(fast)) / 2)
        return SpeedGaits.from_gaits([g for _, g in kept] + [gait])

    def snap(self, speed: float, tolerance: float) -> float:
        """The entry's speed within ``tolerance`` of ``speed`` (the nearest), else ``speed``: a regulated gait
        this close to an entry (an exact solve, say) walks the entry rather than a blend next to it."""
        nearest = min(self.speeds, key=lambda v: abs(v - speed))
        return nearest if abs(nearest - speed) <= tolerance else float(speed)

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


@dataclass(frozen=True)
class SpeedStep:
    """What one step walks: its reference (the rate-limited command) and the speed of the gait for it (the
    reference plus the regulator's correction; the reference itself without a regulator)."""

    reference: float
    gait: float


@dataclass
class SpeedRegulator:
    """Step-to-step speed regulation over a gait library.

    Model of the mean forward speed ``v`` of step ``n``: ``v[n] = carry * v[n-1] + (1 - carry) * g[n-1]``,
    ``g[n]`` the speed of the gait walked in step ``n``. A step's speed is set by the momentum it starts
    with, and a gait changes that momentum only at the impact that ends its step, hence ``g[n-1]``: AMBER in
    MuJoCo switched at footstrike 4 from its 0.377 to a 0.45 m/s gait walked 0.369, 0.374, 0.408, 0.420,
    0.428 m/s in the steps ending at footstrikes 4-8 (``carry`` 0.5-0.7, about 0.65). Told after footstrike
    ``k`` the measured speed of step ``k`` and the gait under way in step ``k + 1`` (and, from its last call,
    the gait of step ``k``), :meth:`gait_for` predicts steps ``k + 1`` and ``k + 2`` and gives the gait speed
    for step ``k + 2`` whose step ``k + 3`` is predicted at the reference, within ``max_correction`` of it and
    clamped to ``[low, high]`` (the library). ``carry`` 0 is no regulation: the gait of the reference.

    No integral term: without it the steady speed is off by part of the robot's lag against its gaits
    (MuJoCo's AMBER walks 1-2 % slower than its gaits), and an integral term made the regulator ring when the
    robot's carry-over is not the model's (``test_gait_blend``)."""

    carry: float
    max_correction: float
    low: float = -math.inf
    high: float = math.inf
    _walking: tuple[int, float] | None = None         # (step, its gait speed) from the last call

    def __post_init__(self):
        if not 0.0 <= self.carry < 1.0:
            raise ValueError(f"carry must be in [0, 1), got {self.carry}")
        if not self.max_correction >= 0.0:
            raise ValueError(f"max_correction must be >= 0, got {self.max_correction}")

    def gait_for(self, reference: float, measured: tuple[int, float] | None, walking: float) -> float:
        """The gait speed for the step after next. ``measured``: (step count at the step's end, its mean
        speed) of the step that just ended, or None (unknown: no correction); ``walking``: the gait speed of
        the step now under way."""
        if self.carry == 0.0 or measured is None or not all(map(math.isfinite, (measured[1], walking))):
            self._walking = None
            return self._clamp(reference, reference)
        step, speed = int(measured[0]), float(measured[1])
        ended = self._walking[1] if self._walking is not None and self._walking[0] == step else walking
        self._walking = (step + 1, walking)
        next_speed = self.carry * speed + (1.0 - self.carry) * ended
        after_next = self.carry * next_speed + (1.0 - self.carry) * walking
        return self._clamp((reference - self.carry * after_next) / (1.0 - self.carry), reference)

    def _clamp(self, gait: float, reference: float) -> float:
        gait = reference + max(-self.max_correction, min(self.max_correction, gait - reference))
        return min(max(gait, self.low), self.high)


GAIT_DEADBAND = 0.01        # m/s: a regulated gait this close to the one in force or requested is not requested


@dataclass
class SpeedSchedule:
    """Which speed the next step walks: the commanded one, at most ``max_change`` m/s from the reference of
    the gait in force, requested ahead of the footstrike at which it takes over (a newer request replaces a
    pending one); with a ``regulator``, the gait of a corrected speed for that reference. Fed the
    controller's step count, gait switch count and whether a gait is pending."""

    running: float                      # reference of the gait in force
    max_change: float
    regulator: SpeedRegulator | None = None
    running_gait: float | None = None   # speed of the gait in force (its reference without a regulator)
    pending: SpeedStep | None = None    # requested, not yet in force
    took_over_step: int | None = None   # the footstrike at which the latest requested gait took over
    _switches_at_request: int = 0

    def __post_init__(self):
        if self.running_gait is None:
            self.running_gait = self.running

    def observe(self, steps: int, gait_switches: int, gait_pending: bool) -> bool:
        """Note a pending gait's take-over; True when it happened since the last observation."""
        if self.pending is None or gait_pending or gait_switches <= self._switches_at_request:
            return False
        self.running, self.running_gait = self.pending.reference, self.pending.gait
        self.pending, self.took_over_step = None, int(steps)
        return True

    def wanted(self, commanded: float | None, measured: tuple[int, float] | None = None) -> SpeedStep | None:
        """The step to request now, or None (no command, or it is requested or in force already).
        ``measured``: the regulator's (step count, measured speed) of the step that just ended."""
        if commanded is None:
            return None
        reference = next_speed(self.running, commanded, self.max_change)
        gait = reference if self.regulator is None else self.regulator.gait_for(reference, measured, self.running_gait)
        settled = self.pending or SpeedStep(self.running, self.running_gait)
        if abs(reference - settled.reference) <= SAME_SPEED and abs(gait - settled.gait) <= \
                (GAIT_DEADBAND if self.regulator is not None else SAME_SPEED):
            return None
        return SpeedStep(reference, gait)

    def requested(self, step: SpeedStep, gait_switches: int) -> None:
        self.pending, self._switches_at_request = step, int(gait_switches)


@dataclass(frozen=True)
class NextStep:
    """What to request after a footstrike or a new command: the step, its gait, and why a blend was refused
    (empty when it was not: then the gait is the library's blend or entry for ``step.gait``)."""

    step: SpeedStep
    gait: Gait
    refused: str = ""


def next_step(schedule: SpeedSchedule, gaits: SpeedGaits, commanded: float | None,
              measured: tuple[int, float] | None = None) -> NextStep | None:
    """The controller's rule for the next step's gait (the controller node and the ROS-free evaluation both
    use it): the schedule's step, its gait speed snapped to an entry within GAIT_DEADBAND (an exact solve
    is walked rather than a blend beside it), the library's gait for it, or its nearest entry where the
    blend is refused. None: nothing to request."""
    wanted = schedule.wanted(commanded, measured)
    if wanted is None:
        return None
    wanted = SpeedStep(wanted.reference, gaits.snap(wanted.gait, GAIT_DEADBAND))
    try:
        return NextStep(wanted, gaits.gait_for(wanted.gait))
    except SpeedGaitError as error:
        gait = gaits.nearest(wanted.gait)
        return NextStep(SpeedStep(wanted.reference, gait_speed(gait)), gait, str(error))
