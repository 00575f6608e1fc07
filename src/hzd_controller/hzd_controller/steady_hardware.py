"""A robot that holds one state: the in-process hardware for dry runs, tests and benchmarks.

It implements the full :class:`HardwareInterface` contract (lifecycle, read, write, counters) with no
transport: every ``read`` returns the configured state stamped with the current time, and ``write``
keeps the last command (ignored unless active), so the controller, its loop and the node can run with
no robot and no simulator.
"""

from __future__ import annotations

import time

import numpy as np

from hzd_core.gait import Gait
from hzd_core.hardware import DriverCounters, HardwareInterface, HardwareSettings, RobotState


class SteadyHardware(HardwareInterface):
    def __init__(self, coordinate_names, joint_names, q, dq=None, contact=(True, False), *, clock=time.monotonic):
        self.coordinate_names = list(coordinate_names)
        self.joint_names = list(joint_names)
        self._q = _readonly(q)
        self._dq = _readonly(np.zeros_like(self._q) if dq is None else dq)
        if self._q.shape != (len(self.coordinate_names),) or self._dq.shape != self._q.shape:
            raise ValueError("q and dq need one value per coordinate")
        self._contact = np.array(contact, dtype=bool)
        self._clock = clock
        self._counters = DriverCounters()
        self.configured = False
        self.active = False
        self.last_command = np.zeros(len(self.joint_names))

    @classmethod
    def from_gait(cls, gait: Gait, **options) -> SteadyHardware:
        """Standing still in the gait's post-impact posture, stance foot down."""
        return cls(gait.coordinates, gait.actuated, gait.post_impact_q, np.zeros(len(gait.coordinates)), **options)

    def configure(self) -> None:
        self.configured = True

    def activate(self) -> None:
        if not self.configured:
            raise RuntimeError("configure() before activate()")
        self.active = True

    def deactivate(self) -> None:
        self.active = False
        self.last_command = np.zeros(len(self.joint_names))

    def read(self) -> RobotState:
        self._counters.received += 1
        return RobotState(stamp=self._clock(), q=self._q, dq=self._dq, contact=self._contact,
                          sequence=self._counters.received)

    def write(self, torque) -> None:
        if not self.active:
            return
        torque = np.asarray(torque, dtype=float)
        if torque.shape != (len(self.joint_names),):
            raise ValueError(f"torque has shape {torque.shape}, expected ({len(self.joint_names)},)")
        self.last_command = torque.copy()
        self._counters.sent += 1

    def counters(self) -> DriverCounters:
        return DriverCounters(**vars(self._counters))

    def close(self) -> None:
        self.deactivate()
        self.configured = False


def _readonly(values) -> np.ndarray:
    array = np.array(values, dtype=float)
    array.setflags(write=False)
    return array


def create(settings: HardwareSettings) -> SteadyHardware:
    """The ``steady`` hardware plugin: standing in the gait's posture (a gait is required)."""
    if settings.gait is None:
        raise ValueError("the steady hardware stands in a gait's posture: it needs the gait")
    return SteadyHardware.from_gait(settings.gait)
