"""``NativeController``: ``hzd_core.control.HzdController`` running in C (``controller.c``).

The same interface where the control process uses it (``update``, ``request_gait``, ``reset``, ``fault``,
``config``, ``data``, ``stance_foot``, ``pending_gait``, ``tracker``), so the loop, the requests and the
diagnostics do not care which one runs. The gait and the settings are flattened once into the structs of
``hzd_tick.h`` (:func:`gait_struct`, :func:`config_struct`); a gait or robot larger than the fixed arrays
raises :class:`hzd_core.native.NativeUnavailable` (the caller runs the Python controller instead).
"""

from __future__ import annotations

import ctypes
import math
from dataclasses import dataclass

import numpy as np

from hzd_core.control.config import ControllerConfig
from hzd_core.control.controller import ControlInfo, Mode
from hzd_core.control.tracker import GaitTracker
from hzd_core.hardware import RobotState
from hzd_core.native import NativeUnavailable, layout, library

MODES = {layout.MODE_WAITING: Mode.WAITING, layout.MODE_WALKING: Mode.WALKING, layout.MODE_DAMPING: Mode.DAMPING}
STANCES = {"right": layout.STANCE_RIGHT, "left": layout.STANCE_LEFT, "auto": layout.STANCE_AUTO}


def _fits(what: str, size: int, limit: int) -> None:
    if size > limit:
        raise NativeUnavailable(f"the compiled tick holds at most {limit} {what}, this gait has {size}")


def _fill(array, values) -> None:
    values = np.asarray(values, dtype=float).ravel()
    array[: values.size] = values.tolist()


def foot_index(tracker: GaitTracker, config: ControllerConfig) -> dict[str, int]:
    """HzdController's map from foot names to RobotState.contact entries."""
    feet = config.foot_order or (tracker.stance_foot, tracker.swing_foot)
    return {name: i for i, name in enumerate(feet)}


def gait_struct(tracker: GaitTracker, feet: dict[str, int]) -> layout.Gait:
    """The tracker flattened into ``hzd_gait`` (monomial rows, feed-forward table, relabel matrices)."""
    n, m = len(tracker.gait.coordinates), tracker.joint_count
    _fits("coordinates", n, layout.MAX_COORDINATES)
    _fits("joints", m, layout.MAX_JOINTS)
    _fits("Bezier coefficients per output", tracker.polynomial.shape[1], layout.MAX_COEFFICIENTS)
    _fits("feed-forward nodes", len(tracker.feedforward_phase), layout.MAX_NODES)
    gait = layout.Gait()
    gait.coordinates, gait.joints, gait.coefficients = n, m, tracker.polynomial.shape[1]
    gait.joint_index[:m] = [int(i) for i in tracker.joint_index]
    _fill(gait.relabel, tracker.relabel)
    _fill(gait.relabel_joints, tracker.relabel_joints)
    gait.phase_is_time = int(tracker.phase_type == "time")
    _fill(gait.phase_coefficients, tracker.phase_coefficients)
    gait.theta_plus, gait.theta_span, gait.step_duration = tracker.theta_plus, tracker.theta_span, tracker.step_duration
    _fill(gait.polynomial, tracker.polynomial)
    gait.nodes = len(tracker.feedforward_phase)
    _fill(gait.node_phase, tracker.feedforward_phase)
    _fill(gait.node_torque, tracker.feedforward_torque)
    gait.stance_contact = _contact_index(feet, tracker.stance_foot)
    gait.swing_contact = _contact_index(feet, tracker.swing_foot)
    return gait


def _contact_index(feet: dict[str, int], name: str) -> int:
    index = feet.get(name, -1)
    return index if index < layout.MAX_FEET else -1      # beyond the contacts a state carries: never touching


def config_struct(config: ControllerConfig) -> layout.Config:
    """ControllerConfig flattened into ``hzd_config``; a setting the C controller does not implement is refused."""
    if config.balance is not None:       # unavailable, not wrong: the control process then runs the Python tick
        raise NativeUnavailable("the compiled controller has no point-foot balance (ControllerConfig.balance): "
                                "run hzd_core.control.HzdController, the Python one")
    safety = config.safety
    _fits("safety ranges", len(safety.index), layout.MAX_COORDINATES)
    struct = layout.Config()
    for name in ("kp", "kd", "torque_limit", "kd_damping"):
        _fill(getattr(struct, name), getattr(config, name))
    struct.safety_count = len(safety.index)
    struct.safety_index[: len(safety.index)] = [int(i) for i in safety.index]
    _fill(struct.safety_low, safety.low)
    _fill(struct.safety_high, safety.high)
    for k, name in enumerate(safety.names):
        struct.safety_names[k].value = name.encode()[:31]
    struct.feedforward, struct.filter_enabled = int(config.feedforward), int(config.filter_enabled)
    struct.filter_reference_command = int(config.filter_reference == "command")
    struct.check_status, struct.initial_stance = int(config.check_status), STANCES[config.initial_stance]
    struct.feet = min(len(config.foot_order or ("stance", "swing")), layout.MAX_FEET)
    for name in ("stale_timeout", "blend_fraction", "startup_blend_time", "contact_min_phase", "phase_overshoot",
                 "min_step_fraction"):
        setattr(struct, name, float(getattr(config, name)))
    return struct


@dataclass(frozen=True)
class NativeData:
    """A read-only view of the controller's data, with ``ControllerData``'s names."""

    _struct: layout.Controller

    @property
    def mode(self) -> Mode:
        return MODES[self._struct.mode]

    @property
    def reason(self) -> str:
        return self._struct.reason.decode(errors="replace")

    @property
    def steps(self) -> int:
        return int(self._struct.steps)

    @property
    def tau(self) -> float:
        return float(self._struct.tau)

    @property
    def last_impact_phase(self) -> float:
        return float(self._struct.last_impact_phase)

    @property
    def gait_switches(self) -> int:
        return int(self._struct.gait_switches)

    @property
    def mirrored(self) -> bool:
        return bool(self._struct.mirrored)


class NativeController:
    """HzdController's interface over ``hzd_controller``; see the module docstring."""

    def __init__(self, tracker: GaitTracker, config: ControllerConfig):
        if config.kp.shape != (tracker.joint_count,):
            raise ValueError(f"config has {config.kp.shape[0]} gains for {tracker.joint_count} joints")
        self._lib = library()
        self._feet = foot_index(tracker, config)
        self._coordinates = len(tracker.gait.coordinates)
        self._config = config
        self._struct = layout.Controller()
        self._trackers: list[GaitTracker | None] = [tracker, None]      # what each gait slot holds
        self._lib.hzd_controller_init(ctypes.byref(self._struct), ctypes.byref(config_struct(config)),
                                      ctypes.byref(gait_struct(tracker, self._feet)))
        self.data = NativeData(self._struct)
        m = tracker.joint_count
        self._torque = (ctypes.c_double * layout.MAX_JOINTS)()
        self._info = layout.Info()
        self._state = layout.State()
        self._m = m

    @property
    def pointer(self):
        """``hzd_controller *`` for the tick."""
        return ctypes.pointer(self._struct)

    # ------------------------------------------------------------------ requests (any thread)
    @property
    def config(self) -> ControllerConfig:
        return self._config

    @config.setter
    def config(self, config: ControllerConfig) -> None:
        """New settings from the next tick (the gains of a running controller)."""
        struct = config_struct(config)
        self._lib.hzd_controller_set_config(ctypes.byref(self._struct), ctypes.byref(struct))
        self._config = config

    @property
    def tracker(self) -> GaitTracker:
        return self._trackers[self._struct.current]

    @property
    def pending_gait(self) -> GaitTracker | None:
        pending = self._struct.pending
        return self._trackers[pending] if pending >= 0 else None

    def request_gait(self, tracker: GaitTracker) -> None:
        """Switch to ``tracker`` at the next footstrike (never mid-step)."""
        current = self.tracker
        same_layout = (tuple(tracker.gait.coordinates) == tuple(current.gait.coordinates)
                       and tracker.joint_names == current.joint_names)
        if not same_layout:
            raise ValueError("the new gait must have the same coordinates and actuated joints as the current one")
        struct = gait_struct(tracker, self._feet)
        self._trackers[1 - self._struct.current] = tracker
        self._lib.hzd_controller_request_gait(ctypes.byref(self._struct), ctypes.byref(struct))

    def reset(self) -> None:
        self._lib.hzd_controller_reset(ctypes.byref(self._struct))

    def fault(self, reason: str) -> None:
        self._lib.hzd_controller_fault(ctypes.byref(self._struct), reason.encode(errors="replace"))

    @property
    def stance_foot(self) -> str:
        tracker = self.tracker
        return tracker.swing_foot if self._struct.mirrored else tracker.stance_foot

    # ------------------------------------------------------------------ the tick (tests; the loop uses hzd_tick)
    def update(self, state: RobotState | None, now: float) -> tuple[np.ndarray, ControlInfo]:
        """HzdController.update through C: the same torque and ControlInfo."""
        pointer = None
        if state is not None:
            pointer = ctypes.byref(self._fill_state(state))
        self._lib.hzd_controller_update(ctypes.byref(self._struct), pointer, float(now), self._torque,
                                        ctypes.byref(self._info))
        return self.info_from_struct(self._info, state)

    def info_from_struct(self, info: layout.Info, state: RobotState | None) -> tuple[np.ndarray, ControlInfo]:
        m = self._m
        torque = np.array(info.torque[:m])
        mode = MODES[info.mode]
        result = ControlInfo(
            stamp=float(info.stamp), mode=mode, reason=self.data.reason,
            tau=float(info.tau) if mode is Mode.WALKING else math.nan, stance_foot=self.stance_foot,
            steps=int(info.steps), impact=bool(info.impact), position=np.array(info.position[:m]),
            velocity=np.array(info.velocity[:m]), torque=torque, state=state,
        )
        return torque, result

    def _fill_state(self, state: RobotState) -> layout.State:
        n = self._coordinates
        q, dq = np.asarray(state.q, dtype=float), np.asarray(state.dq, dtype=float)
        if q.shape != (n,) or dq.shape != (n,):
            raise ValueError(f"state has {q.size} positions and {dq.size} velocities, expected {n}")
        struct = self._state
        struct.stamp = float(state.stamp)
        struct.q[:n] = q.tolist()
        struct.dq[:n] = dq.tolist()
        contact = [bool(value) for value in np.asarray(state.contact).ravel()[: layout.MAX_FEET]]
        struct.contact[:] = [int(value) for value in contact] + [0] * (layout.MAX_FEET - len(contact))
        struct.sequence = int(state.sequence) % 2**32
        struct.status = int(state.status)
        return struct
