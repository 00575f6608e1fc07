"""The HZD tracking control law: phase -> Bezier outputs -> joint PD (+ feed-forward) -> saturation.

``HzdController`` pairs immutable settings (a :class:`GaitTracker` and a :class:`ControllerConfig`)
with a small mutable :class:`ControllerData` (which leg is stance, when the step started, the
output-filter offset, the mode). ``update(state, now)`` is called once per tick by the loop thread
and is the only method that changes that data; the other threads (ROS callbacks) only *request*
changes (``request_gait``, ``reset``, ``fault``), which the next ``update`` applies. So a gait switch
never tears a tick, and no lock is taken on the 1 kHz path.

Frames. The gait is defined with its ``stance_foot`` (the right foot for AMBER-3M) on the ground.
While the other foot is the stance foot, the measured state is mapped into the gait's frame with the
gait's relabel matrix R (q_gait = R q), and the torque back with R_a^T (R_a, the actuated block of
R, is orthogonal: power is preserved). Every vector in ``ControlInfo`` is in the robot's frame.

Modes. WAITING until the first usable state (zero torque); WALKING; DAMPING (u = -kd_damping * dq,
latched until ``reset()``) on a stale state, a non-finite value, a non-zero driver status, a
coordinate outside the safety limits, a non-finite torque (never sent), or a fault reported by the loop.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from enum import StrEnum

import numpy as np

from hzd_core.control.blend import OutputOffset
from hzd_core.control.config import ControllerConfig
from hzd_core.control.tracker import GaitTracker
from hzd_core.hardware import RobotState


class Mode(StrEnum):
    WAITING = "waiting"
    WALKING = "walking"
    DAMPING = "damping"


@dataclass(slots=True)
class ControlInfo:
    """What one tick decided; robot frame, actuated order. Positions are NaN where nothing is commanded."""

    stamp: float
    mode: Mode
    reason: str
    tau: float
    stance_foot: str
    steps: int
    impact: bool
    position: np.ndarray       # commanded joint positions (rad)
    velocity: np.ndarray       # commanded joint velocities (rad/s)
    torque: np.ndarray         # joint torques written to the hardware (N m)
    state: RobotState | None


@dataclass(slots=True)
class ControllerData:
    """The controller's mutable state; written only by ``HzdController.update``."""

    tracker: GaitTracker
    mode: Mode = Mode.WAITING
    reason: str = "no state yet"
    mirrored: bool = False                 # True while the gait's swing foot is the physical stance foot
    step_start: float = 0.0
    steps: int = 0
    gait_switches: int = 0
    offset: OutputOffset | None = None
    swing_contact_before: bool = True
    tau: float = float("nan")
    last_impact_phase: float = float("nan")   # phase at the last footstrike: < 1 early, > 1 late
    lift_off_offset: np.ndarray | None = None  # the balance's swing foot off the plan at this step's start (m)
    last_position: np.ndarray = field(default_factory=lambda: np.zeros(0))  # robot frame
    last_velocity: np.ndarray = field(default_factory=lambda: np.zeros(0))


class HzdController:
    """Tracks one gait (switchable at footstrike) with joint PD; see the module docstring."""

    def __init__(self, tracker: GaitTracker, config: ControllerConfig):
        if config.kp.shape != (tracker.joint_count,):
            raise ValueError(f"config has {config.kp.shape[0]} gains for {tracker.joint_count} joints")
        self.config = config
        self.data = ControllerData(tracker=tracker)
        self._pending_gait: deque[GaitTracker] = deque(maxlen=1)   # newest request wins
        self._pending_fault: deque[str] = deque(maxlen=1)
        self._reset_requested = False
        self._negative_limit = -config.torque_limit
        feet = config.foot_order or (tracker.stance_foot, tracker.swing_foot)
        self._foot_index = {name: i for i, name in enumerate(feet)}
        self._joints = _selector(tracker.joint_index)   # a slice when the joints are contiguous in q (faster)
        self._nan_joints = np.full(tracker.joint_count, np.nan)
        self._nan_joints.setflags(write=False)
        if config.balance is not None:
            config.balance.orbit(tracker)        # its tables now, not in the first tick

    # ------------------------------------------------------------------ requests (any thread)
    @property
    def tracker(self) -> GaitTracker:
        return self.data.tracker

    @property
    def pending_gait(self) -> GaitTracker | None:
        try:
            return self._pending_gait[0]
        except IndexError:          # none requested, or taken by the loop thread just now
            return None

    def request_gait(self, tracker: GaitTracker) -> None:
        """Switch to ``tracker`` at the next footstrike (never mid-step)."""
        current = self.data.tracker
        same_layout = (tuple(tracker.gait.coordinates) == tuple(current.gait.coordinates)
                       and tracker.joint_names == current.joint_names)
        if not same_layout:
            raise ValueError("the new gait must have the same coordinates and actuated joints as the current one")
        if self.config.balance is not None:
            self.config.balance.orbit(tracker)   # in the requester's thread, not at the footstrike that takes it
        self._pending_gait.append(tracker)

    def reset(self) -> None:
        """Leave the damping mode (or restart walking): the next tick starts again from the measured pose."""
        self._reset_requested = True

    def fault(self, reason: str) -> None:
        """Latch the damping mode at the next tick (used by the loop when a tick raised)."""
        self._pending_fault.append(reason)

    # ------------------------------------------------------------------ the tick
    def update(self, state: RobotState | None, now: float) -> tuple[np.ndarray, ControlInfo]:
        """One tick: joint torques (robot frame, actuated order, saturated) and what was decided.

        ``now`` is the controller's clock (``time.monotonic()``, the clock of ``state.stamp``)."""
        data = self.data
        if self._reset_requested:
            self._reset_requested = False
            data.mode, data.reason, data.offset = Mode.WAITING, "reset", None
        if self._pending_fault:
            self._enter_damping(self._pending_fault.popleft())
        if data.mode is Mode.DAMPING:
            return self._damping(state, now)

        problem = self._state_problem(state, now)
        if problem is not None:
            if data.mode is Mode.WAITING and (state is None or problem.startswith("stale")):
                data.reason = problem
                return self._idle(state, now)
            self._enter_damping(problem)
            return self._damping(state, now)
        if data.mode is Mode.WAITING:
            self._start_walking(state, now)
        return self._track(state, now)

    # ------------------------------------------------------------------ safety
    def _state_problem(self, state: RobotState | None, now: float) -> str | None:
        config = self.config
        if state is None:
            return "no state from the hardware"
        age = now - state.stamp
        if age > config.stale_timeout:
            return f"stale state: {age * 1e3:.1f} ms old (limit {config.stale_timeout * 1e3:.1f} ms)"
        q, dq = state.q, state.dq
        n = len(self.data.tracker.gait.coordinates)
        if len(q) != n or len(dq) != n:
            return f"state has {len(q)} positions and {len(dq)} velocities, expected {n}"
        if not math.isfinite(float(q @ q + dq @ dq)):   # NaN and inf propagate through the dot products
            return "non-finite value in the measured q or dq"
        if config.check_status and state.status:
            return f"driver status 0x{state.status:x}"
        return config.safety.violation(q)

    def _enter_damping(self, reason: str) -> None:
        data = self.data
        data.mode, data.reason, data.offset = Mode.DAMPING, reason, None

    def _damping(self, state: RobotState | None, now: float):
        """u = -kd_damping * dq, from a fresh state only; non-finite velocities count as zero."""
        config = self.config
        torque = np.zeros(self.data.tracker.joint_count)
        if state is not None and now - state.stamp <= config.stale_timeout:
            try:
                joint_velocity = np.asarray(state.dq, dtype=float)[self.data.tracker.joint_index]
            except (IndexError, ValueError):
                joint_velocity = None
            if joint_velocity is not None:
                joint_velocity = np.where(np.isfinite(joint_velocity), joint_velocity, 0.0)
                torque = np.minimum(np.maximum(-config.kd_damping * joint_velocity, self._negative_limit),
                                    config.torque_limit)
        return torque, self._info(now, state, torque, impact=False)

    def _idle(self, state, now):
        torque = np.zeros(self.data.tracker.joint_count)
        return torque, self._info(now, state, torque, impact=False)

    # ------------------------------------------------------------------ walking
    def _start_walking(self, state: RobotState, now: float) -> None:
        """First usable state (or after reset): choose the stance leg and blend from the measured pose."""
        data, config = self.data, self.config
        tracker = data.tracker
        stance = tracker.stance_foot
        if config.initial_stance == "left":
            stance = tracker.swing_foot
        elif config.initial_stance == "auto":
            touching = [name for name, i in self._foot_index.items() if i < len(state.contact) and state.contact[i]]
            if len(touching) == 1:
                stance = touching[0]
        data.mirrored = stance != tracker.stance_foot
        data.step_start = now
        data.swing_contact_before = self._swing_contact(state)
        data.offset = None
        data.mode, data.reason = Mode.WALKING, ""
        q_gait, dq_gait = self._to_gait_frame(state)
        if config.balance is not None:
            data.lift_off_offset = config.balance.lift_off_offset(tracker, q_gait)
        if config.filter_enabled and config.startup_blend_time > 0:
            tau, dtau = tracker.phase(q_gait, dq_gait, 0.0)
            desired, slope = self._desired(tracker, tau)
            if config.balance is not None:       # the blend starts from what the balance will ask
                desired = config.balance.targets(tracker, q_gait, dq_gait, tau, desired, data.lift_off_offset)
            index = tracker.joint_index
            data.offset = OutputOffset.matching(
                position_error=q_gait[index] - desired,
                velocity_error=dq_gait[index] - slope * dtau,
                start=now,
                span=config.startup_blend_time,
                clock="time",
                rate=1.0 / config.startup_blend_time,
            )

    def _track(self, state: RobotState, now: float):
        data, config = self.data, self.config
        tracker = data.tracker
        q_gait, dq_gait = self._to_gait_frame(state)
        tau, dtau = tracker.phase(q_gait, dq_gait, now - data.step_start)

        swing_contact = self._swing_contact(state)
        impact = self._is_footstrike(tau, swing_contact, now)
        data.swing_contact_before = swing_contact
        if impact:
            q_gait, dq_gait, tau, dtau = self._footstrike(state, now, tau)
            tracker = data.tracker
        data.tau = tau

        position, slope = self._desired(tracker, tau)
        velocity = slope * dtau
        if config.balance is not None:
            position = config.balance.targets(tracker, q_gait, dq_gait, tau, position, data.lift_off_offset)
        if data.offset is not None:
            position, velocity = self._apply_offset(position, velocity, tau, dtau, now)

        joints = self._joints
        torque = config.kp * (position - q_gait[joints]) + config.kd * (velocity - dq_gait[joints])
        if config.feedforward:
            torque = torque + tracker.feedforward(tau)
        torque = np.minimum(np.maximum(torque, self._negative_limit), config.torque_limit)
        if not math.isfinite(float(torque @ torque)):     # NaN survives the clamp: a bad gait or a bug
            self._enter_damping(f"non-finite torque at phase {tau:.3f} (the gait's outputs or feed-forward)")
            return self._damping(state, now)

        if data.mirrored:   # back to the robot's frame
            back = tracker.relabel_joints.T
            torque, position, velocity = back @ torque, back @ position, back @ velocity
        data.last_position, data.last_velocity = position, velocity
        return torque, self._info(now, state, torque, impact, position, velocity)

    def _apply_offset(self, position, velocity, tau, dtau, now):
        data = self.data
        offset = data.offset
        raw = ((tau if offset.clock == "phase" else now) - offset.start) / offset.span
        if raw >= 1.0:
            data.offset = None
            return position, velocity
        ds_dt = 0.0 if raw < 0.0 else (dtau if offset.clock == "phase" else 1.0) / offset.span
        shift, rate = offset.evaluate(max(raw, 0.0), ds_dt)
        return position + shift, velocity + rate

    def _desired(self, tracker: GaitTracker, tau: float) -> tuple[np.ndarray, np.ndarray]:
        """y_d and dy_d/dtau; continued linearly (C1) for a little beyond [0, 1], then held."""
        if 0.0 <= tau <= 1.0:
            return tracker.desired(tau)
        margin = self.config.phase_overshoot
        end = 1.0 if tau > 1.0 else 0.0
        position, slope = tracker.desired(end)
        beyond = tau - end
        if abs(beyond) >= margin:
            return position + slope * math.copysign(margin, beyond), 0.0 * slope
        return position + slope * beyond, slope

    # ------------------------------------------------------------------ footstrike
    def _swing_contact(self, state: RobotState) -> bool:
        tracker = self.data.tracker
        swing = tracker.stance_foot if self.data.mirrored else tracker.swing_foot
        i = self._foot_index.get(swing)
        return bool(i is not None and i < len(state.contact) and state.contact[i])

    def _is_footstrike(self, tau: float, swing_contact: bool, now: float) -> bool:
        data, config = self.data, self.config
        if now - data.step_start < config.min_step_fraction * data.tracker.step_duration:
            return False
        # An edge, not a level: in double support (standing, a flat-footed start) the swing foot is
        # down all along, and only a new touchdown is a footstrike; otherwise the phase decides.
        touched_down = swing_contact and not data.swing_contact_before and tau > config.contact_min_phase
        return touched_down or tau >= 1.0 + config.phase_overshoot

    def _footstrike(self, state: RobotState, now: float, tau_before: float):
        """Relabel the legs, restart the phase, apply a pending gait, and start the output filter."""
        data, config = self.data, self.config
        data.last_impact_phase = tau_before
        data.mirrored = not data.mirrored
        data.steps += 1
        data.step_start = now
        if self._pending_gait:
            data.tracker = self._pending_gait.popleft()
            data.gait_switches += 1
        tracker = data.tracker
        data.swing_contact_before = self._swing_contact(state)
        q_gait, dq_gait = self._to_gait_frame(state)
        tau, dtau = tracker.phase(q_gait, dq_gait, 0.0)
        data.offset = None
        if config.balance is not None:    # the balance's lift-off fade is its post-impact filter (no blend_fraction)
            data.lift_off_offset = config.balance.lift_off_offset(tracker, q_gait)
        elif config.filter_enabled:
            index = tracker.joint_index
            # Velocities jump at impact (the new stance leg reverses), so the blend always starts from the
            # measured velocity; the position starts from the measured outputs or from the last command.
            reference_position, reference_velocity = q_gait[index], dq_gait[index]
            if config.filter_reference == "command" and len(data.last_position) == tracker.joint_count:
                to_gait = tracker.relabel_joints if data.mirrored else np.eye(tracker.joint_count)
                reference_position = to_gait @ data.last_position
            desired, slope = self._desired(tracker, tau)
            nominal_rate = 1.0 / tracker.step_duration
            data.offset = OutputOffset.matching(
                position_error=reference_position - desired,
                velocity_error=reference_velocity - slope * dtau,
                start=tau,
                span=config.blend_fraction,
                clock="phase",
                rate=max(dtau, 0.5 * nominal_rate) / config.blend_fraction,
            )
        return q_gait, dq_gait, tau, dtau

    # ------------------------------------------------------------------ helpers
    def _to_gait_frame(self, state: RobotState) -> tuple[np.ndarray, np.ndarray]:
        if not self.data.mirrored:
            return state.q, state.dq
        relabel = self.data.tracker.relabel
        return relabel @ state.q, relabel @ state.dq

    def _stance_foot(self) -> str:
        tracker = self.data.tracker
        return tracker.swing_foot if self.data.mirrored else tracker.stance_foot

    @property
    def stance_foot(self) -> str:
        """The robot's foot that is the stance foot now (a model foot name)."""
        return self._stance_foot()

    def _info(self, now, state, torque, impact, position=None, velocity=None) -> ControlInfo:
        data = self.data
        return ControlInfo(
            stamp=now,
            mode=data.mode,
            reason=data.reason,
            tau=data.tau if data.mode is Mode.WALKING else float("nan"),
            stance_foot=self._stance_foot(),
            steps=data.steps,
            impact=impact,
            position=self._nan_joints if position is None else position,
            velocity=self._nan_joints if velocity is None else velocity,
            torque=torque,
            state=state,
        )


def _selector(index: np.ndarray):
    """``slice(a, b)`` if ``index`` is a contiguous increasing range, else ``index`` itself."""
    if len(index) and np.array_equal(index, np.arange(index[0], index[0] + len(index))):
        return slice(int(index[0]), int(index[0]) + len(index))
    return index
