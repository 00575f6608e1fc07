"""``evaluate_gait``: one closed-loop run of a gait under a terrain and a perturbation.

The controller is :class:`hzd_core.control.HzdController` -- the code the 1 kHz node runs -- with
the node's defaults (kp = 200 N m/rad, kd = 20 N m s/rad, feed-forward, output filter, the model's torque
limit). Engine and controller run in lockstep on the simulated clock, as fast as the CPU allows:
read the state, ``update``, apply the torque for one 1 ms tick.

The run fails (and stops) when

* the robot has fallen (AMBER-3M: the hip below 0.55 m above the ground under it, or the torso
  pitched past 1 rad; Atalante: the COM below 0.4 m, the paper's criterion);
* the controller leaves WALKING (its damping mode: safety limits, non-finite state, ...);
* no footstrike for ``STALL_STEPS`` nominal step durations (stopped walking);
* the engine reports that the robot left its model (hybrid engine: lift-off, slip, stubbing).

Atalante gait files run in MuJoCo on flat ground (the exoskeleton's study); its zero dynamics are
the pelvis' forward position/velocity over the stance sole.

It walked when it completed ``steps`` steps. With ``safety=False`` the controller's joint/pitch
safety ranges (the hardware clamps of amber3m.yaml) are not checked: a simulation study can then
compare gaits whose nominal motion leaves those ranges; falls are still detected physically.
"""

from __future__ import annotations

import math
import time

import numpy as np

from hzd_core import robots
from hzd_core.control import ControllerConfig, GaitTracker, HzdController, Mode, SafetyLimits
from hzd_core.evaluation.engines import CONTROL_PERIOD, make_engine
from hzd_core.evaluation.results import (
    TIME_CAP,
    EvaluationResult,
    Perturbation,
    StepRecord,
    convergence_measures,
)
from hzd_core.gait import Gait
from hzd_core.hardware import RobotState
from hzd_core.sim.terrain import parse_terrain

POST_IMPACT_DELAY = 0.02    # s after a footstrike where the "post-impact" zero-dynamics state is read
STALL_STEPS = 3.0           # nominal step durations without a footstrike -> stopped walking
ENGINES = ("mujoco", "hybrid")


def evaluate_gait(gait: Gait, *, terrain="flat", steps: int = 20, engine: str = "mujoco",
                  perturbation: Perturbation | str | None = None, seed: int | None = None,
                  safety: bool = True, max_time: float | None = None, record_every: int = 2,
                  name: str | None = None, controller: str = "hzd",
                  controller_options: dict | None = None, engine_wrapper=None,
                  on_footstrike=None) -> EvaluationResult:
    """Walk ``gait`` for ``steps`` steps on ``terrain`` in ``engine``; see the module docstring.

    ``terrain``: a :class:`Terrain` or spec (``flat``, ``slope:1``, ``step:0.02@1``, ``rough:0.01:3``);
    ``rough:AMP`` without a seed takes ``seed``. ``perturbation``: a :class:`Perturbation` or its spec
    (``push:0.3@5``). ``record_every``: keep every k-th tick's zero-dynamics sample.
    ``controller``: ``"hzd"`` (the node's HzdController) or ``"ideal"`` (the planner's IO-linearising
    closed loop, :mod:`.ideal`; hybrid engine only).
    ``engine_wrapper``: optional ``callable(engine) -> engine`` applied to the engine before the run
    (the reality-gap study, :mod:`.gap`, wraps it to change the simulated robot); None: the engine as is.
    ``on_footstrike``: optional ``callable(controller, state, now)`` called on the first walking tick and after
    every footstrike, with the state the controller saw: where a caller requests the next step's gait (the
    speed study, :mod:`.speed_study`, steers it as the controller node does).
    """
    if engine not in ENGINES:
        raise ValueError(f"unknown engine {engine!r}; expected one of {ENGINES}")
    if not isinstance(steps, int) or steps < 1:
        raise ValueError(f"steps must be a positive integer, got {steps!r}")
    terrain = parse_terrain(_seeded(terrain, seed))
    if isinstance(perturbation, str):
        perturbation = Perturbation.parse(perturbation)
    tracker = GaitTracker.from_gait(gait)
    control = make_controller(controller, gait, tracker, engine=engine, safety=safety, options=controller_options)
    sim = make_engine(engine, gait, terrain)
    if engine_wrapper is not None:
        sim = engine_wrapper(sim)
    max_time = max_time if max_time is not None else steps * gait.step_duration * 3.0 + 2.0
    run = _Run(gait, tracker, control, sim, perturbation, record_every, on_footstrike)
    started = time.perf_counter()
    failure = run.walk(steps, max_time)
    result = run.result(name or _gait_name(gait), engine, terrain.spec, failure, steps)
    result.wall_time = time.perf_counter() - started
    return result


CONTROLLERS = ("hzd", "ideal")


def make_controller(kind: str, gait: Gait, tracker: GaitTracker, *, engine: str, safety: bool = True,
                    options: dict | None = None):
    """The node's HzdController (node defaults, ``options`` override) or the ideal IO-linearising one."""
    options = dict(options or {})
    if kind == "hzd":
        if not safety:
            options["safety"] = SafetyLimits.none()
        for key, value in robots.robot(gait.robot).evaluation_defaults(gait).items():
            options.setdefault(key, value)
        return HzdController(tracker, ControllerConfig.for_tracker(tracker, **options))
    if kind == "ideal":
        if engine != "hybrid":
            raise ValueError("the ideal (IO-linearising) controller runs in the hybrid engine only")
        from hzd_core.evaluation.ideal import IdealController

        return IdealController(gait, **options)
    raise ValueError(f"unknown controller {kind!r}; expected one of {CONTROLLERS}")


class _Run:
    """The mutable bookkeeping of one run (kept apart from the immutable gait/tracker)."""

    def __init__(self, gait, tracker, controller, sim, perturbation, record_every, on_footstrike=None):
        self.gait, self.tracker, self.controller, self.sim = gait, tracker, controller, sim
        self.on_footstrike = on_footstrike
        self.perturbation = perturbation
        self.record_every = max(1, int(record_every))
        self.coefficients = np.asarray(tracker.phase_coefficients)
        self.relabel = np.asarray(tracker.relabel)
        self.records: list[StepRecord] = []
        self.step_start, self.step_torque, self.samples = 0.0, 0.0, []
        self.push_time: float | None = None
        self.pushed = False
        self.ticks = 0
        self.failure_time: float | None = None

    def zero_dynamics(self, q, dq) -> tuple[float, float]:
        """(p_hip, dp_hip): linearised hip position over the stance foot and its rate, gait frame (or the
        engine's own zero-dynamics coordinate when it has one)."""
        own = self.sim.zero_dynamics(q, dq, self.controller.data.mirrored)
        if own is not None:
            return own
        if self.controller.data.mirrored:
            q, dq = self.relabel @ q, self.relabel @ dq
        return float(self.coefficients @ q), float(self.coefficients @ dq)

    def walk(self, steps: int, max_time: float) -> str:
        sim, controller = self.sim, self.controller
        stall = STALL_STEPS * self.gait.step_duration
        self._schedule_push(0.0)             # a push during step 0
        # An engine behind a driver protocol (gap.GapEngine with its network link) hands the RobotState the
        # driver read: stamped when it was first read, None before the first. Otherwise: a fresh state a tick.
        read_state = getattr(sim, "read_state", None)
        started = False
        while sim.time < max_time:
            now = sim.time
            if read_state is None:
                q, dq, contact = sim.state()
                state = RobotState(stamp=now, q=q, dq=dq, contact=contact)
            else:
                state = read_state()
                q, dq = (None, None) if state is None else (state.q, state.dq)
            torque, info = controller.update(state, now)
            if info.mode is Mode.WAITING and not started:
                sim.advance(torque)          # no state has reached the controller yet (a lost first packet)
                self.ticks += 1
                continue
            if info.mode is not Mode.WALKING:
                return self._fail(f"controller {info.mode.value}: {info.reason}", now)
            if info.impact:
                self._close_step(now)
            if self.on_footstrike is not None and (info.impact or not started):
                self.on_footstrike(controller, state, now)
            started = True
            if info.impact:
                if len(self.records) >= steps:
                    return ""
                self._schedule_push(now)
            problem = sim.failure()
            if problem:
                return self._fail(problem, now)
            if now - self.step_start > stall:
                return self._fail(f"no footstrike for {stall:.2f} s (stopped walking)", now)
            if self.ticks % self.record_every == 0:
                self.samples.append(self.zero_dynamics(q, dq))
            self.step_torque += float(torque @ torque) * CONTROL_PERIOD
            if self.push_time is not None and not self.pushed and now >= self.push_time:
                sim.push(self.perturbation.base_velocity)
                self.pushed = True
            sim.advance(torque)
            self.ticks += 1
        return self._fail(f"{TIME_CAP} {max_time:.1f} s reached after {len(self.records)} steps", sim.time)

    def _schedule_push(self, now: float) -> None:
        p = self.perturbation
        if p is not None and self.push_time is None and len(self.records) == p.at_step:
            self.push_time = now + p.phase_delay * self.gait.step_duration

    def _close_step(self, now: float) -> None:
        samples = np.asarray(self.samples, dtype=float).reshape(-1, 2)
        # The post-impact sample is taken a little after the footstrike: MuJoCo's soft impact lasts a few
        # ms, and the same delay in both engines keeps their numbers comparable.
        k = min(int(round(POST_IMPACT_DELAY / (CONTROL_PERIOD * self.record_every))), len(samples) - 1)
        first = tuple(samples[k]) if len(samples) else (math.nan, math.nan)
        self.records.append(StepRecord(index=len(self.records), start_time=self.step_start,
                                       duration=now - self.step_start, torque_squared=self.step_torque,
                                       post_impact=first, samples=samples,
                                       impact_phase=float(self.controller.data.last_impact_phase)))
        self.step_start, self.step_torque, self.samples = now, 0.0, []

    def _fail(self, reason: str, now: float) -> str:
        self.failure_time = now
        return reason

    def result(self, name, engine, terrain_spec, failure, steps) -> EvaluationResult:
        records = self.records[1:] if len(self.records) > 1 else self.records   # step 0 starts from rest pose
        torque = float(np.mean([r.torque_squared for r in records])) if records else math.nan
        push_step = self.perturbation.at_step if self.perturbation is not None else None
        velocities = [r.post_impact[1] for r in self.records]   # sampled POST_IMPACT_DELAY after footstrike
        reference = _reference_velocity(velocities, push_step)
        deviation, factor, settle = convergence_measures(velocities, push_step=push_step, reference=reference)
        return EvaluationResult(
            gait_name=name, engine=engine, terrain=terrain_spec,
            perturbation=self.perturbation.spec if self.perturbation is not None else None,
            walked=failure == "" and len(self.records) >= steps, steps=len(self.records),
            time_to_failure=None if failure == "" else self.failure_time, failure=failure,
            sim_time=self.sim.time, torque_squared_per_step=torque, records=self.records,
            deviation=deviation, convergence_factor=factor, steps_to_converge=settle, ticks=self.ticks)


def _reference_velocity(velocities, push_step) -> float:
    """The settled post-impact hip velocity before the push (mean of up to 3 steps); without a push the
    mean over the run (so the deviation is the step-to-step spread)."""
    if push_step is not None and push_step >= 2:
        return float(np.mean(velocities[max(1, push_step - 2):push_step + 1]))
    rest = velocities[1:] or velocities
    return float(np.mean(rest)) if rest else math.nan


def _seeded(terrain, seed):
    if isinstance(terrain, str):
        fields = terrain.strip().lower().partition("@")[0].split(":")
        if fields[0] == "rough" and len(fields) == 2:
            if seed is None:
                raise ValueError(f"terrain {terrain!r} needs a seed (rough:AMP:SEED, or seed=...)")
            body, at_sign, at = terrain.partition("@")
            return f"{body}:{int(seed)}" + (f"@{at}" if at_sign else "")
    return terrain


def _gait_name(gait: Gait) -> str:
    w = gait.weights
    return f"{gait.robot} (w1={w.get('w1', float('nan')):g}, w2={w.get('w2', float('nan')):g})"
