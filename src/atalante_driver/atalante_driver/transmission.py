"""Unit conversions between the motor drives' numbers and the model's SI joint quantities.

All numbers come from the model's parameter file (``atalante.yaml`` through ``hzd_core.atalante.model``:
``joints`` and ``drivers``; a flat-foot robot file's derived one: ``actuators`` and ``drivers``), per joint in
the model's actuated order:

* joint torque = gear_ratio * torque_constant * motor current (efficiency 1: ASSUMPTION);
* currents are clamped to +-max_current, torques to +-torque limit (both clamps apply);
* joint angle = encoder counts / counts_per_rev * 2 pi (joint-side absolute encoders).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from atalante_driver import protocol
from hzd_core.atalante.model import build_model
from hzd_core.flat_foot.model import FlatFootModel


@dataclass(frozen=True)
class Transmission:
    joint_names: tuple[str, ...]
    torque_per_amp: np.ndarray       # N m (joint) per A (motor)
    max_current: np.ndarray          # A
    torque_limit: np.ndarray         # N m
    counts_per_rev: int
    current_rate_limit: float        # A per tick

    @classmethod
    def from_model(cls, model: FlatFootModel | None = None) -> Transmission:
        model = build_model() if model is None else model
        protocol.check_joints(model.name, model.actuated)
        drivers = model.parameters["drivers"]
        return cls(
            joint_names=tuple(model.actuated),
            torque_per_amp=_frozen(model.actuator_array("torque_per_amp")),
            max_current=_frozen(model.actuator_array("max_current")),
            torque_limit=_frozen(model.actuator_array("torque")),
            counts_per_rev=int(drivers["encoder_counts_per_rev"]),
            current_rate_limit=float(drivers["current_rate_limit"]),
        )

    @property
    def counts_per_radian(self) -> float:
        return self.counts_per_rev / (2.0 * math.pi)

    # np.minimum/np.maximum: a few times cheaper than np.clip on 12 values (this runs every tick).
    def clamp_torque(self, torque: np.ndarray) -> np.ndarray:
        return np.minimum(np.maximum(np.asarray(torque, dtype=float), -self.torque_limit), self.torque_limit)

    def clamp_current(self, current: np.ndarray) -> np.ndarray:
        return np.minimum(np.maximum(np.asarray(current, dtype=float), -self.max_current), self.max_current)

    def torque_to_current(self, torque: np.ndarray) -> np.ndarray:
        """Clamped torque -> clamped current."""
        return self.clamp_current(self.clamp_torque(torque) / self.torque_per_amp)

    def current_to_torque(self, current: np.ndarray) -> np.ndarray:
        """Clamped current -> clamped torque (what a drive actually produces)."""
        return self.clamp_torque(self.clamp_current(current) * self.torque_per_amp)

    def rate_limit(self, previous: np.ndarray, target: np.ndarray) -> np.ndarray:
        """``target`` moved at most ``current_rate_limit`` (A) away from ``previous``, per joint."""
        step = np.asarray(target, dtype=float) - previous
        return previous + np.minimum(np.maximum(step, -self.current_rate_limit), self.current_rate_limit)

    def angle_to_counts(self, angle: np.ndarray) -> np.ndarray:
        return np.rint(np.asarray(angle, dtype=float) * self.counts_per_radian).astype(np.int64)

    def counts_to_angle(self, counts) -> np.ndarray:
        return np.asarray(counts, dtype=float) / self.counts_per_radian


def _frozen(array: np.ndarray) -> np.ndarray:
    array = np.array(array, dtype=float)
    array.setflags(write=False)
    return array
