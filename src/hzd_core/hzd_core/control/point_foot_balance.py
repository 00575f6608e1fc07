"""Balance of a 3D point-foot biped: its outputs in task space, and the swing foot placed by the ALIP.

A point foot leaves the base free to turn about the contact, so joint-space outputs make the whole robot an
inverted pendulum on a stance leg held rigid: its orbit is unstable a step at a time (Bolt's by ~2.5) and
nothing in the outputs acts on it. This module changes what the stance and swing legs track, every tick, as the
controllers of Cassie and of the ODRI robots do:

* the **stance leg** holds the base's roll and pitch, and its height over the contact, on the planned orbit
  (its joints from inverse kinematics with the base where it is measured horizontally, regularised towards the
  Bezier outputs), so the base stays level
  and the centre of mass alone rolls over the contact like a linear inverted pendulum;
* the **swing leg** puts the foot where the plan puts it relative to the stance point, in the world (so a
  tilted base does not move the foot), turned to the robot's measured heading; plus
* a **foot placement** that cancels the pendulum's deviation from the plan (Gong and Grizzle's angular momentum
  about the contact point, ALIP): the deviation of the centre of mass and of ``L / (m H)`` from the orbit's at
  the same phase, carried to the footstrike by the pendulum's solution, gives the foot offset
  ``gain * dL_T / (omega tanh(omega T))`` that returns the momentum to the orbit's at the end of the next step
  (gain 1: the pendulum's deadbeat law).

What the controller tracks stays the planned orbit where the robot is on it: on the orbit, these targets are the
gait's Bezier outputs (the stance and swing feet, the base rotation and height, all at their planned values).
The joint velocities tracked are still the outputs', and the feed-forward torque the gait's.

:class:`PointFootBalance` holds the robot's kinematics (a Pinocchio model) and the settings; its tables of the
planned orbit are built per gait, once (``GaitTracker.gait``). The controller
(:class:`hzd_core.control.controller.HzdController`) calls :meth:`PointFootBalance.lift_off_offset` at each footstrike
and :meth:`PointFootBalance.targets` every tick.
"""

from __future__ import annotations

import math
import threading
from collections import OrderedDict
from dataclasses import dataclass, field, fields

import numpy as np
import pinocchio as pin

IK_ITERATIONS = 6
IK_TOLERANCE = 1e-5              # rad: a smaller Gauss-Newton step ends the inverse kinematics
IK_STEP = 0.2                    # rad: the largest joint change of one step
IK_REGULARISATION = 1e-3         # m^2 / rad^2: the pull of the inverse kinematics towards the Bezier outputs
ORBIT_SAMPLES = 101              # phases the orbit's tables hold (interpolated linearly between)
CACHED_GAITS = 16                # gaits whose tables a balance keeps (a speed library's, a switch's)


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a x b`` of two 3-vectors (numpy's cross costs ~20 us a call, and a tick calls it several times)."""
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


def _solve_3x3(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a^-1 b`` for a symmetric positive definite 3 x 3 ``a``, by its adjugate (numpy's solve: ~20 us a call)."""
    cofactors = np.array([_cross(a[1], a[2]), _cross(a[2], a[0]), _cross(a[0], a[1])])
    return cofactors @ b / float(a[0] @ cofactors[0])


def _heading(yaw: float) -> np.ndarray:
    """The rotation by ``yaw`` about the vertical."""
    return base_rotation(0.0, 0.0, yaw)


def heading(q: np.ndarray, rotation: np.ndarray | None = None) -> float:
    """Where the base's x axis points on the floor (rad about the vertical): turning the robot about the
    vertical by an angle adds it here, which the chain's innermost yaw does not do once the base is tilted.
    ``rotation``: the base's, when the caller has it already."""
    rotation = base_rotation(q[3], q[4], q[5]) if rotation is None else rotation
    return math.atan2(rotation[1, 0], rotation[0, 0])


def smoothstep(x: float) -> float:
    x = min(max(x, 0.0), 1.0)
    return x * x * (3.0 - 2.0 * x)


def base_rotation(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """The base's rotation on the base joints' chain roll, then pitch, then yaw: ``Rx Ry Rz``."""
    cr, sr, cp, sp, cy, sy = math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch), math.cos(yaw), \
        math.sin(yaw)
    rx = np.array([[1.0, 0.0, 0.0], [0.0, cr, -sr], [0.0, sr, cr]])
    ry = np.array([[cp, 0.0, sp], [0.0, 1.0, 0.0], [-sp, 0.0, cp]])
    rz = np.array([[cy, -sy, 0.0], [sy, cy, 0.0], [0.0, 0.0, 1.0]])
    return rx @ ry @ rz


def _hermite(nodes: np.ndarray, values: np.ndarray, slopes: np.ndarray, x: float) -> tuple[np.ndarray, np.ndarray]:
    """The cubic Hermite interpolant of ``values`` (rows at ``nodes``, derivatives ``slopes``) and its derivative
    at ``x``."""
    i = int(min(max(np.searchsorted(nodes, x, side="right") - 1, 0), len(nodes) - 2))
    h = nodes[i + 1] - nodes[i]
    s = (x - nodes[i]) / h
    h00, h10, h01, h11 = 2 * s**3 - 3 * s**2 + 1, s**3 - 2 * s**2 + s, -2 * s**3 + 3 * s**2, s**3 - s**2
    d00, d10, d01, d11 = (6 * s**2 - 6 * s) / h, 3 * s**2 - 4 * s + 1, (-6 * s**2 + 6 * s) / h, 3 * s**2 - 2 * s
    value = h00 * values[i] + h10 * h * slopes[i] + h01 * values[i + 1] + h11 * h * slopes[i + 1]
    slope = d00 * values[i] + d10 * slopes[i] + d01 * values[i + 1] + d11 * slopes[i + 1]
    return value, slope


@dataclass(frozen=True)
class BalanceSettings:
    """How the swing foot is placed (robot file: ``controller.balance``)."""

    placement_gain: float = 1.0          # 1: the pendulum's deadbeat placement; 0: the plan's foot position
    placement_window: tuple[float, float] = (0.1, 0.7)   # phase: the placement grows (smoothstep) over it
    lift_off_fade: float = 0.3           # phase: where the swing foot left the floor off the plan, fading out
    max_joint_offset: float = 0.6        # rad: the targets stay this close to the Bezier outputs

    def __post_init__(self):
        object.__setattr__(self, "placement_window", tuple(self.placement_window))    # a robot file's list
        low, high = self.placement_window
        if not (math.isfinite(self.placement_gain) and self.placement_gain >= 0.0):
            raise ValueError(f"placement_gain must be finite and non-negative, got {self.placement_gain!r}")
        if not 0.0 <= low < high <= 1.0:
            raise ValueError(f"placement_window must be 0 <= start < end <= 1 (phases), got {self.placement_window!r}")
        if not 0.0 < self.lift_off_fade <= 1.0:
            raise ValueError(f"lift_off_fade must be in (0, 1] (a phase), got {self.lift_off_fade!r}")
        if not self.max_joint_offset > 0.0:
            raise ValueError(f"max_joint_offset must be positive, got {self.max_joint_offset!r}")


BALANCE_KEYS = tuple(setting.name for setting in fields(BalanceSettings))


@dataclass(frozen=True)
class _Orbit:
    """A gait's planned orbit at its nodes (gait frame): what the balance holds the robot to."""

    phase: np.ndarray                    # N, increasing in [0, 1]
    base: np.ndarray                     # N x 5: roll, pitch, yaw, height over the stance point, heading
    swing: np.ndarray                    # N x 3: swing foot minus stance point, world
    pendulum: np.ndarray                 # N x 4: centre of mass over the stance point (x, y), L / (m H) (x, y)
    omega: float                         # sqrt(g / H), H the mean height of the centre of mass
    step_duration: float

    def at(self, table: np.ndarray, tau: float) -> np.ndarray:
        """The table's row at phase ``tau`` (clipped to [0, 1]), linear between its evenly spaced phases."""
        position = min(max(tau, 0.0), 1.0) * (len(self.phase) - 1)
        i = min(int(position), len(self.phase) - 2)
        share = position - i
        return (1.0 - share) * table[i] + share * table[i + 1]


@dataclass(frozen=True, eq=False)
class PointFootBalance:
    """Task-space outputs and ALIP foot placement of a point-foot biped, for :class:`HzdController`."""

    model: pin.Model                     # the robot's Pinocchio model, its base on six joints x y z roll pitch yaw
    stance_frame: str                    # the stance and swing points in the gait's frame (stance: the right leg)
    swing_frame: str
    joint_index: np.ndarray              # the actuated joints' indices in q (the controller's order)
    settings: BalanceSettings = field(default_factory=BalanceSettings)

    def __post_init__(self):
        self._derive()

    def _derive(self) -> None:
        """Check the model and keep what every tick needs (also after unpickling: a spawned control process)."""
        model = self.model
        for name in (self.stance_frame, self.swing_frame):
            if not model.existFrame(name):
                raise ValueError(f"the balance's frame {name!r} is not in the robot's model")
        chains = [list(model.supports[model.frames[model.getFrameId(name)].parentJoint])
                  for name in (self.stance_frame, self.swing_frame)]
        shared_depth = 0                 # the joints both legs hang from: the universe and the base's six
        while shared_depth < min(map(len, chains)) and chains[0][shared_depth] == chains[1][shared_depth]:
            shared_depth += 1
        if shared_depth != 7 or not all(model.joints[j].nq == 1 for j in range(1, model.njoints)):
            raise ValueError("the balance needs a base on six one-degree-of-freedom joints (x y z roll pitch yaw) "
                             "and one-degree-of-freedom leg joints")
        joint_index = list(np.asarray(self.joint_index))
        legs = []
        for chain in chains:
            rows = [int(model.idx_qs[j]) for j in chain[shared_depth:]]
            if len(rows) != 3 or any(row not in joint_index for row in rows):
                raise ValueError("the balance needs three actuated joints per point-foot leg")
            legs.append((np.array(rows), np.array([joint_index.index(row) for row in rows])))
        derived = {"_legs": tuple(legs),        # (q rows, controller rows) of the stance and the swing leg
                   "_frames": (model.getFrameId(self.stance_frame), model.getFrameId(self.swing_frame)),
                   "_mass": float(pin.computeTotalMass(model)), "_local": threading.local(),
                   "_orbits": OrderedDict(), "_lock": threading.Lock()}
        for name, value in derived.items():
            object.__setattr__(self, name, value)

    def __getstate__(self) -> dict:
        return {name: getattr(self, name) for name in ("model", "stance_frame", "swing_frame", "joint_index",
                                                       "settings")}

    def __setstate__(self, state: dict) -> None:
        for name, value in state.items():
            object.__setattr__(self, name, value)
        self._derive()

    # ------------------------------------------------------------------ per gait
    def orbit(self, tracker) -> _Orbit:
        """The tables of ``tracker``'s gait: built on first use (~10 ms: the controller asks when a gait is
        given to it, not at the footstrike that takes it), then kept for the last ``CACHED_GAITS`` gaits."""
        gait = tracker.gait
        with self._lock:
            entry = self._orbits.get(id(gait))
            if entry is not None and entry[0] is gait:       # an id a collected gait left is not its gait
                self._orbits.move_to_end(id(gait))
                return entry[1]
        orbit = self._build_orbit(tracker)
        with self._lock:
            self._orbits[id(gait)] = (gait, orbit)
            while len(self._orbits) > CACHED_GAITS:
                self._orbits.popitem(last=False)
        return orbit

    def _build_orbit(self, tracker) -> _Orbit:
        """The orbit the controller's reference describes, on a fine grid of phases: the joints the Bezier
        outputs, the base's rotation the nodes' cubic Hermite interpolant (what Hermite-Simpson collocation
        integrates), the stance point held."""
        gait, duration = tracker.gait, float(tracker.gait.step_duration)
        trajectory = gait.trajectory
        node_phase = np.asarray(trajectory["t"], dtype=float) / float(np.asarray(trajectory["t"])[-1])
        rotation = np.asarray(trajectory["q"], dtype=float)[:, 3:6]
        rotation_slope = np.asarray(trajectory["dq"], dtype=float)[:, 3:6] * duration
        phases = np.linspace(0.0, 1.0, ORBIT_SAMPLES)
        base, swing, pendulum, heights = [], [], [], []
        for tau in phases:
            q, dq = self._orbit_state(tracker, tau, *_hermite(node_phase, rotation, rotation_slope, tau), duration)
            stance_point, swing_point = self._feet(q)
            base.append([q[3], q[4], q[5], q[2] - stance_point[2], heading(q)])
            swing.append(swing_point - stance_point)
            state, height = self._pendulum(q, dq)
            pendulum.append(state)
            heights.append(height)
        gravity = -float(self.model.gravity.linear[2])
        return _Orbit(phase=phases, base=np.array(base), swing=np.array(swing), pendulum=np.array(pendulum),
                      omega=math.sqrt(gravity / float(np.mean(heights))), step_duration=duration)

    def _orbit_state(self, tracker, tau, rotation, rotation_slope, duration) -> tuple[np.ndarray, np.ndarray]:
        """The orbit's state at ``tau``, the stance point at the origin and still."""
        model, data = self.model, self._data()
        joints, joint_slopes = tracker.desired(tau)
        q, dq = np.zeros(model.nq), np.zeros(model.nv)
        q[3:6], dq[3:6] = rotation, rotation_slope / duration
        q[self.joint_index], dq[self.joint_index] = joints, joint_slopes / duration
        pin.framesForwardKinematics(model, data, q)
        q[:3] = -data.oMf[self._frames[0]].translation
        jacobian = pin.computeFrameJacobian(model, data, q, self._frames[0], pin.LOCAL_WORLD_ALIGNED)[:3]
        dq[:3] = -(jacobian[:, 3:] @ dq[3:])       # the base's slides move the point one to one
        return q, dq

    # ------------------------------------------------------------------ kinematics
    def _data(self) -> pin.Data:
        data = getattr(self._local, "data", None)       # one per thread: the planner node's executor threads
        if data is None:
            data = self._local.data = self.model.createData()
        return data

    def _feet(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        data = self._data()
        pin.framesForwardKinematics(self.model, data, q)
        return tuple(data.oMf[frame].translation.copy() for frame in self._frames)

    def _pendulum(self, q: np.ndarray, dq: np.ndarray) -> tuple[np.ndarray, float]:
        """(centre of mass over the stance point (x, y), L / (m H) (x, y)) and H, the height over it; L the
        angular momentum about the stance point."""
        model, data = self.model, self._data()
        angular_about_com = pin.computeCentroidalMomentum(model, data, q, dq).angular.copy()   # kinematics too
        pin.updateFramePlacements(model, data)
        offset = data.com[0] - data.oMf[self._frames[0]].translation
        angular = angular_about_com + _cross(offset, self._mass * data.vcom[0])
        height = float(offset[2])
        scale = self._mass * height
        return np.array([offset[0], offset[1], angular[1] / scale, -angular[0] / scale]), height

    def _leg_joints(self, q: np.ndarray, leg: int, target: np.ndarray, reference: np.ndarray) -> np.ndarray:
        """The leg's joints nearest to putting its point at ``target`` (base frame: the base at the origin,
        unrotated) while staying near the Bezier outputs ``reference``: Gauss-Newton on
        ``|fk(x) - target|^2 + IK_REGULARISATION |x - reference|^2`` from the outputs, within ``max_joint_offset``
        of them. The regularisation keeps a direction the leg can barely move the point in (the knee near
        straight) from asking for large joint motions."""
        model, data = self.model, self._data()
        rows, _ = self._legs[leg]
        frame = self._frames[leg]
        trial = np.zeros(model.nq)
        trial[6:] = q[6:]
        trial[rows] = reference
        for _ in range(IK_ITERATIONS):
            jacobian = pin.computeFrameJacobian(model, data, trial, frame, pin.LOCAL_WORLD_ALIGNED)  # and kinematics
            error = target - pin.updateFramePlacement(model, data, frame).translation
            leg_jacobian = jacobian[:3, rows]                # one-dof joints: their v index is their q index
            gradient = leg_jacobian.T @ error - IK_REGULARISATION * (trial[rows] - reference)
            step = _solve_3x3(leg_jacobian.T @ leg_jacobian + IK_REGULARISATION * np.eye(3), gradient)
            trial[rows] += np.clip(step, -IK_STEP, IK_STEP)
            if float(np.abs(step).max()) < IK_TOLERANCE:
                break
        limit = self.settings.max_joint_offset
        return np.clip(trial[rows], reference - limit, reference + limit)

    # ------------------------------------------------------------------ the controller's calls
    def lift_off_offset(self, tracker, q_gait: np.ndarray) -> np.ndarray:
        """At a footstrike: how far the new swing foot is from the plan's over the stance point (m, the gait's
        heading frame); the swing target starts there and fades onto the plan."""
        orbit = self.orbit(tracker)
        stance_point, swing_point = self._feet(q_gait)
        turn = _heading(heading(q_gait) - orbit.at(orbit.base, 0.0)[4])
        return turn.T @ (swing_point - stance_point) - orbit.swing[0]

    def targets(self, tracker, q_gait: np.ndarray, dq_gait: np.ndarray, tau: float, outputs: np.ndarray,
                lift_off_offset: np.ndarray) -> np.ndarray:
        """Joint position targets (controller order) at phase ``tau`` from the measured state (gait frame), the
        Bezier outputs there, and the step's :meth:`lift_off_offset`. The plan is turned about the stance point
        by the base's measured heading off the plan's."""
        orbit = self.orbit(tracker)
        stance_point, _ = self._feet(q_gait)
        base = orbit.at(orbit.base, tau)
        measured = base_rotation(q_gait[3], q_gait[4], q_gait[5])
        turn = _heading(heading(q_gait, measured) - base[4])
        targets = np.array(outputs, dtype=float)
        (_, stance), (_, swing) = self._legs
        targets[stance] = self._stance_targets(q_gait, stance_point, base, turn, targets[stance])
        targets[swing] = self._swing_targets(orbit, q_gait, dq_gait, tau, stance_point, measured, turn,
                                             lift_off_offset, targets[swing])
        return targets

    def _stance_targets(self, q_gait, stance_point, base, turn, outputs) -> np.ndarray:
        """The stance leg's joints holding the base at its planned rotation (turned) and height over the point,
        where the base is measured horizontally."""
        wanted = turn @ base_rotation(base[0], base[1], base[2])
        base_position = np.array([q_gait[0], q_gait[1], stance_point[2] + base[3]])
        return self._leg_joints(q_gait, 0, wanted.T @ (stance_point - base_position), outputs)

    def _swing_targets(self, orbit, q_gait, dq_gait, tau, stance_point, measured, turn, lift_off_offset,
                       outputs) -> np.ndarray:
        """The swing leg's joints putting the foot at the plan's place over the stance point (turned), off by the
        lift-off offset (fading out) and by the placement (growing in), from the measured base."""
        settings = self.settings
        relative = orbit.at(orbit.swing, tau) + lift_off_offset * (1.0 - smoothstep(tau / settings.lift_off_fade))
        if settings.placement_gain:
            start, end = settings.placement_window
            share = smoothstep((tau - start) / (end - start))
            relative[:2] += share * self._placement(orbit, q_gait, dq_gait, tau, turn)
        return self._leg_joints(q_gait, 1, measured.T @ (stance_point + turn @ relative - q_gait[:3]), outputs)

    def _placement(self, orbit: _Orbit, q_gait, dq_gait, tau: float, turn: np.ndarray) -> np.ndarray:
        """The foot offset (x, y, the gait's heading frame) that returns the pendulum to the orbit a step later."""
        state, _ = self._pendulum(q_gait, dq_gait)
        back = turn[:2, :2].T
        deviation = np.concatenate([back @ state[:2], back @ state[2:]]) - orbit.at(orbit.pendulum, tau)
        omega, remaining = orbit.omega, max(orbit.step_duration * (1.0 - tau), 0.0)
        momentum_at_footstrike = (omega * math.sinh(omega * remaining) * deviation[:2]
                                  + math.cosh(omega * remaining) * deviation[2:])
        return (self.settings.placement_gain * momentum_at_footstrike
                / (omega * math.tanh(omega * orbit.step_duration)))
