"""Controller settings (immutable) and the robot limits they are read from.

Default gains, in joint units (N m/rad, N m s/rad), checked by ``test_control_gains.py`` on the
AMBER-3M joint inertias (reflected rotor inertia 0.426 kg m^2 plus the leg, 0.47-0.85 kg m^2)
with the 1 ms tick and one tick of delay, and by walking the planner's gaits in MuJoCo
(``benchmarks/bench_controller.py --walk``):

* ``kp = 200`` N m/rad, ``kd = 20`` N m s/rad: joint bandwidth 15-20 rad/s, damping ratio 0.8-1.0.
  The planner shapes its gaits (and their saltation matrices) for the output dynamics
  ``ddy + 20 dy + 100 y = 0`` (omega_n = 10 rad/s, critically damped); joint PD of about that
  bandwidth and damping tracks them best. The lab's ``P = 400, D = 4`` read in joint units
  leaves a damping ratio of 0.07-0.15 (the lab's numbers are in their controller's units), and
  kp = 400 with kd = 20 made the (1, 1) gait's swing foot scuff and the robot fall forward in
  simulation, where kp = 100-200 with kd = 10-30 walked it.
* ``kd_damping = 10`` N m s/rad in the safe mode: a joint moving at 2 rad/s meets 20 N m.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml

from hzd_core.control.point_foot_balance import PointFootBalance

DEFAULT_KP = 200.0
DEFAULT_KD = 20.0
DEFAULT_KD_DAMPING = 10.0


@dataclass(frozen=True)
class SafetyLimits:
    """Closed ranges [low, high] on some coordinates of q (model order); outside -> damping mode."""

    index: np.ndarray          # coordinates that are checked
    low: np.ndarray
    high: np.ndarray
    names: tuple[str, ...]

    @classmethod
    def none(cls) -> SafetyLimits:
        return cls(np.zeros(0, dtype=int), np.zeros(0), np.zeros(0), ())

    @classmethod
    def from_model(cls, model: dict, coordinates) -> SafetyLimits:
        """Read the ``safety`` section: keys are coordinate names, or names without their R/L side suffix."""
        section = model.get("safety") or {}
        index, low, high, names = [], [], [], []
        for i, name in enumerate(coordinates):
            bounds = section.get(name, section.get(name[:-1] if name[-1:] in ("R", "L") else name))
            if bounds is None:
                continue
            lo, hi = (float(value) for value in bounds)
            if not lo < hi:
                raise ValueError(f"safety range of {name} is empty: [{lo}, {hi}]")
            index.append(i)
            low.append(lo)
            high.append(hi)
            names.append(name)
        return cls(np.array(index, dtype=int), np.array(low), np.array(high), tuple(names))

    def violation(self, q: np.ndarray) -> str | None:
        """None if q is inside every range, else a sentence naming the first offending coordinate."""
        if len(self.index) == 0:
            return None
        values = q[self.index]
        outside = (values < self.low) | (values > self.high)
        if not outside.any():
            return None
        k = int(np.argmax(outside))
        return f"{self.names[k]} = {values[k]:.4f} outside safety range [{self.low[k]}, {self.high[k]}]"


@dataclass(frozen=True)
class ControllerConfig:
    """Everything the control law needs besides the gait. Gains are per actuated joint (gait order)."""

    kp: np.ndarray
    kd: np.ndarray
    torque_limit: np.ndarray                     # symmetric saturation, N m
    kd_damping: np.ndarray
    safety: SafetyLimits = field(default_factory=SafetyLimits.none)
    feedforward: bool = True
    stale_timeout: float = 0.005                 # s: a state older than this (5 ticks at 1 kHz) -> damping
    blend_fraction: float = 0.25                 # desired-output filter spans this fraction of the step phase
    startup_blend_time: float = 0.5              # s: from the pose at start/reset onto the gait, in time
    filter_reference: str = "actual"             # where the post-impact blend starts, in position: "actual"
                                                 # (measured outputs) or "command" (the last command, so the
                                                 # commanded position is exactly continuous); in velocity it
                                                 # always starts from the measured (post-impact) velocity
    filter_enabled: bool = True
    contact_min_phase: float = 0.5               # a swing-foot touchdown (rising contact) after this phase
                                                 # is a footstrike
    phase_overshoot: float = 0.05                # footstrike assumed when tau >= 1 + this, contact or not
    min_step_fraction: float = 0.25              # no footstrike earlier than this fraction of step_duration
    initial_stance: str = "right"                # "right": the gait's stance foot (the right one on both
                                                 # robots) is the stance foot, as at the gait's post-impact
                                                 # state; "left": the other; "auto": from the contacts (a
                                                 # double-support start can fool it: the swing foot is down)
    foot_order: tuple[str, ...] | None = None    # foot names in RobotState.contact's order; None: the gait's
                                                 # (stance_foot, swing_foot), i.e. [right, left] as the drivers send
    check_status: bool = True                    # a non-zero driver status word -> damping
    balance: PointFootBalance | None = None      # a point-foot robot's task-space outputs and foot placement

    def __post_init__(self):
        if self.filter_reference not in ("actual", "command"):
            raise ValueError(f"filter_reference must be 'actual' or 'command', got {self.filter_reference!r}")
        if self.initial_stance not in ("auto", "right", "left"):
            raise ValueError(f"initial_stance must be 'auto', 'right' or 'left', got {self.initial_stance!r}")
        if not 0.0 < self.blend_fraction <= 1.0:
            raise ValueError(f"blend_fraction must be in (0, 1], got {self.blend_fraction}")
        if not self.stale_timeout > 0:
            raise ValueError(f"stale_timeout must be positive, got {self.stale_timeout}")
        for name in ("kp", "kd", "torque_limit", "kd_damping"):
            value = getattr(self, name)
            if np.any(value < 0) or not np.all(np.isfinite(value)):
                raise ValueError(f"{name} must be finite and non-negative, got {value}")

    @classmethod
    def for_tracker(
        cls,
        tracker,
        *,
        kp=DEFAULT_KP,
        kd=DEFAULT_KD,
        kd_damping=DEFAULT_KD_DAMPING,
        torque_limit=None,
        model: dict | None = None,
        **options,
    ) -> ControllerConfig:
        """Settings for a gait: torque and safety limits from the gait's robot model file unless given."""
        m = tracker.joint_count
        if model is None:
            model = load_model(tracker.gait.model_file)
        if torque_limit is None:
            torque_limit = (model.get("limits") or {}).get("torque")
            if torque_limit is None:
                raise ValueError("the robot model has no limits.torque: give torque_limit explicitly")
        safety = options.pop("safety", None)
        if safety is None:
            safety = SafetyLimits.from_model(model, tracker.gait.coordinates)
        return cls(
            kp=_per_joint(kp, m, "kp"),
            kd=_per_joint(kd, m, "kd"),
            torque_limit=_per_joint(torque_limit, m, "torque_limit"),
            kd_damping=_per_joint(kd_damping, m, "kd_damping"),
            safety=safety,
            **options,
        )


def controller_model(gait, model_file=None) -> tuple[dict, Path]:
    """The robot model a controller drives ``gait`` with: its *own* (``model_file``, else the packaged
    model of the gait's robot), never the file the gait names. The safety ranges and torque limits come
    from it. A gait whose recorded planning model (content hash) differs is refused: it was planned for
    another robot, or with other limits."""
    from hzd_core.models import model_digest, model_file_for

    path = Path(model_file) if model_file else model_file_for(gait.robot)
    model = load_model(path)
    planned, own = gait.planned_model_digest(), model_digest(path)
    if planned and planned != own:
        raise ValueError(
            f"the gait was planned on another robot model (sha256 {planned[:12]}...) than this controller's "
            f"{path} (sha256 {own[:12]}...): plan it again for this model, or give the planning model as robot_model"
        )
    return model, path


def load_model(path) -> dict:
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"robot model file {path} not found (the gait's robot.model)")
    with open(path) as handle:
        return yaml.safe_load(handle)


def _per_joint(value, m: int, name: str) -> np.ndarray:
    array = np.asarray(value, dtype=float)
    if array.ndim == 0:
        array = np.full(m, float(array))
    if array.shape != (m,):
        raise ValueError(f"{name} needs one value or {m} (one per actuated joint), got shape {array.shape}")
    array = array.copy()
    array.setflags(write=False)
    return array
