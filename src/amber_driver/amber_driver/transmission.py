"""Unit conversions between the boards' raw numbers and the model's SI joint quantities.

Numbers come from ``amber3m.yaml`` (``transmission`` and ``limits``):

* joint torque = ``joint_torque_per_amp`` * motor current (the gear is inside that factor:
  motor torque constant = joint_torque_per_amp / gear_ratio);
* joint angle = encoder counts / (counts_per_rev * gear_ratio) * 2 pi (motor-side encoder);
* torso pitch = counts / (torso_counts_per_rev * torso_reduction) * 2 pi.

Currents are clamped to +-``max_current``, torques to +-``limits.torque``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import numpy as np
import yaml


def default_model_file() -> Path:
    """amber3m.yaml as hzd_core's model registry knows it (the one place that names each robot's file)."""
    from hzd_core.models import model_file_for

    return model_file_for("amber3m")


@dataclass(frozen=True)
class Transmission:
    gear_ratio: float
    joint_torque_per_amp: float
    max_current: float
    torque_limit: float
    encoder_counts_per_rev: int
    torso_encoder_counts_per_rev: int
    torso_encoder_reduction: float

    @classmethod
    def from_parameters(cls, parameters: dict) -> Transmission:
        t = parameters["transmission"]
        return cls(
            gear_ratio=float(t["gear_ratio"]),
            joint_torque_per_amp=float(t["joint_torque_per_amp"]),
            max_current=float(t["max_current"]),
            torque_limit=float(parameters["limits"]["torque"]),
            encoder_counts_per_rev=int(t["encoder_counts_per_rev"]),
            torso_encoder_counts_per_rev=int(t["torso_encoder_counts_per_rev"]),
            torso_encoder_reduction=float(t["torso_encoder_reduction"]),
        )

    @classmethod
    def from_file(cls, model_file: str | Path | None = None) -> Transmission:
        with open(model_file or default_model_file()) as handle:
            return cls.from_parameters(yaml.safe_load(handle))

    # ------------------------------------------------------------ torque <-> current
    @property
    def motor_torque_constant(self) -> float:
        """N m per A at the motor shaft."""
        return self.joint_torque_per_amp / self.gear_ratio

    # Cached: these run in the 1 kHz tick (np.clip's wrapper alone costs more than the two ufuncs).
    @cached_property
    def current_limit(self) -> float:
        """The tighter of the current limit and the torque limit, in amperes."""
        return min(self.max_current, self.torque_limit / self.joint_torque_per_amp)

    @cached_property
    def torque_clamp(self) -> float:
        """The joint torque that the current limit allows, N m (commands are clamped to it)."""
        return self.current_limit * self.joint_torque_per_amp

    def torque_to_current(self, torque) -> np.ndarray:
        """Joint torques (N m) -> motor currents (A), clamped to the current limit."""
        return _clamp(np.asarray(torque, dtype=float) / self.joint_torque_per_amp, self.current_limit)

    def current_to_torque(self, current) -> np.ndarray:
        """Motor currents (A) -> joint torques (N m), the current clamped first (as a drive does)."""
        return _clamp(np.asarray(current, dtype=float), self.current_limit) * self.joint_torque_per_amp

    def clamp_torque(self, torque) -> np.ndarray:
        return _clamp(np.asarray(torque, dtype=float), self.torque_clamp)

    # ------------------------------------------------------------ encoders
    @cached_property
    def joint_counts_per_radian(self) -> float:
        return self.encoder_counts_per_rev * self.gear_ratio / (2.0 * math.pi)

    @cached_property
    def pitch_counts_per_radian(self) -> float:
        return self.torso_encoder_counts_per_rev * self.torso_encoder_reduction / (2.0 * math.pi)

    def counts_to_joint_angle(self, counts) -> np.ndarray:
        return np.asarray(counts, dtype=float) / self.joint_counts_per_radian

    def joint_angle_to_counts(self, angle) -> np.ndarray:
        return np.rint(np.asarray(angle, dtype=float) * self.joint_counts_per_radian).astype(np.int64)

    def counts_to_pitch(self, counts) -> float:
        return float(counts) / self.pitch_counts_per_radian

    def pitch_to_counts(self, pitch: float) -> int:
        return int(round(float(pitch) * self.pitch_counts_per_radian))


def _clamp(values: np.ndarray, limit: float) -> np.ndarray:
    """``np.clip(values, -limit, limit)``; NaN stays NaN (the caller refuses non-finite commands)."""
    return np.minimum(np.maximum(values, -limit), limit)
