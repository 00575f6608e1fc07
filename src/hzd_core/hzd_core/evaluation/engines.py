"""Closed-loop simulation engines for the planar bipeds (AMBER-3M, RABBIT): MuJoCo, and the exact hybrid model.

An engine advances the robot by one control tick (1 ms, torque held: zero-order hold) and answers
``state()`` in the model's coordinates, the robot's frame, contacts ``[right_foot, left_foot]`` --
exactly what the driver gives the 1 kHz controller. It also says when the robot has left what
the engine can represent (``failure()``), e.g. the stance foot lifting off in the hybrid model.

* :class:`MujocoEngine`: :class:`hzd_core.planar.mujoco.PlanarMujocoSim` (soft contacts,
  friction, the torso and knees collide with the ground), two physics steps per tick.
* :class:`HybridEngine`: the model the planner optimises: one stance domain with the stance foot
  pinned (``D ddq + H = B u + J^T lambda``, ``J ddq + dJ dq = 0``), integrated by one classical RK4
  step per tick (fixed step, the controller's torque held), the guard ``h = p_sw^z - ground(p_sw^x)``
  located inside the tick by regula falsi on the RK4 step length, then the plastic impact of the
  reset map (paper eq. 5) and the swap of the stance leg. The robot leaves the model -- a failure
  -- when the stance foot pulls on the ground or slips (``|lambda_t| > mu lambda_n``) for
  ``UNILATERAL_GRACE_TICKS`` ticks in a row, when an impact impulse would pull, or when the swing
  foot sinks ``SINK_LIMIT`` into the ground (scuffing, or stubbing the face of a step).
  Legs are never relabelled in the state: like the real robot, ``q`` stays in the robot's frame
  and the engine tracks which foot is down.
"""

from __future__ import annotations

from functools import lru_cache

import casadi as ca
import numpy as np

from hzd_core import robots
from hzd_core.impact import contact_kkt
from hzd_core.planar.model import PlanarBipedModel, planar_model
from hzd_core.sim.terrain import Terrain, parse_terrain

CONTROL_PERIOD = 0.001      # s: the controller's tick
FRICTION = 0.8              # stance-foot friction coefficient of the hybrid model (MuJoCo's default ground)
SINK_LIMIT = 0.005          # m: a swing foot this far below the ground has struck it (not a guard crossing)
EVENT_ITERATIONS = 40       # at most this many regula falsi iterations locate the guard inside a tick
EVENT_TOLERANCE = 1e-13     # m of swing-foot height at the located impact
UNILATERAL_GRACE_TICKS = 10  # consecutive ticks of a pulling/slipping stance foot before it counts as a failure
GUARD_ARMING_HEIGHT = 0.001  # m: the guard counts only once the swing foot has risen this high (it starts on
                             # the ground, where rounding alone could "cross" it)


class TerrainProfile:
    """Fast ``height(x)`` and ``slope(x)`` of a :class:`Terrain` (vectorised segment search)."""

    def __init__(self, terrain: Terrain):
        self.terrain = terrain
        segments = terrain.segments
        self._x0 = np.array([s.x0 for s in segments])
        self._x1 = np.array([s.x1 for s in segments])
        self._z0 = np.array([s.z0 for s in segments])
        self._slope = np.array([s.slope for s in segments])

    def _index(self, x: float) -> int:
        i = int(np.searchsorted(self._x0, x, side="right")) - 1
        return min(max(i, 0), len(self._x0) - 1)

    def height(self, x: float) -> float:
        """As :meth:`Terrain.height` (the higher side at a step), in O(log n)."""
        i = self._index(x)
        z = self._z0[i] + self._slope[i] * (x - self._x0[i])
        if i > 0 and x <= self._x1[i - 1]:
            z = max(z, self._z0[i - 1] + self._slope[i - 1] * (x - self._x0[i - 1]))
        return float(z)

    def slope(self, x: float) -> float:
        return float(self._slope[self._index(x)])


FALL_HIP_HEIGHT = 0.55      # m above the ground under the hip (nominal 0.82-0.86 m for AMBER-3M)
FALL_PITCH = 1.0            # rad of torso pitch


def planar_fallen(q: np.ndarray, profile: TerrainProfile) -> str | None:
    """Fallen: hip below ``FALL_HIP_HEIGHT`` above the ground under it, or torso pitch past ``FALL_PITCH``."""
    clearance = q[1] - profile.height(float(q[0]))
    if clearance < FALL_HIP_HEIGHT:
        return f"fell: hip {clearance:.2f} m above the ground"
    if abs(q[2]) > FALL_PITCH:
        return f"fell: torso pitch {q[2]:.2f} rad"
    return None


# ---------------------------------------------------------------------- MuJoCo
class PlanarZeroDynamics:
    """A planar biped's zero-dynamics coordinate is its gait's own phase variable: ``zero_dynamics`` answers
    None, and the evaluation reads the phase (an engine with its own coordinate returns ``(p, dp)``)."""

    def zero_dynamics(self, q, dq, mirrored: bool) -> None:
        return None


class MujocoEngine(PlanarZeroDynamics):
    """A planar biped in MuJoCo (built from the gait's robot's parameter file), stepped in lockstep with the
    controller (as fast as possible)."""

    name = "mujoco"

    def __init__(self, gait, terrain: Terrain):
        self.robot = robots.robot(gait.robot)
        self.sim = self.robot.simulation_class()(terrain=terrain, model_file=self.robot.model_file)
        self.profile = TerrainProfile(self.sim.terrain)
        self.substeps = max(1, int(round(CONTROL_PERIOD / self.sim.timestep)))
        self.sim.reset(self.sim.place_on_ground(gait.post_impact_q), gait.post_impact_dq)
        self.impacted = False    # MuJoCo has no discrete impact event; the controller detects footstrikes

    @property
    def time(self) -> float:
        return self.sim.time

    def state(self):
        return self.sim.state()

    @property
    def mjmodel(self):
        """The MuJoCo model being stepped (the reality-gap study edits it)."""
        return self.sim.model

    def advance(self, torque: np.ndarray) -> None:
        self.sim.step(torque, n=self.substeps)

    def physics_step(self, torque: np.ndarray) -> None:
        """One MuJoCo step (not a control tick) with ``torque`` held."""
        self.sim.step(torque, n=1)

    def push(self, base_velocity) -> None:
        self.sim.data.qvel[:3] += np.asarray(base_velocity, dtype=float)

    def failure(self) -> str | None:
        return planar_fallen(self.sim.data.qpos, self.profile)


# ---------------------------------------------------------------------- exact hybrid model
@lru_cache(maxsize=4)
def _stance_functions(model: PlanarBipedModel):
    """CasADi Functions of the right-stance domain, built once per model.

    ``tick(x, u, h) -> (x_next, lambda(x), stance_foot(x), swing_foot(x_next))``: one RK4 step and what
    the engine checks around it, fused into one call (the per-call overhead dominates at this size);
    ``swing_foot(x)``.
    """
    n = model.n
    x, u, h = ca.SX.sym("x", 2 * n), ca.SX.sym("u", model.m), ca.SX.sym("h")

    def accelerations(state):
        q, dq = state[:n], state[n:]
        jacobian = model.stance_jacobian(q)
        kkt = contact_kkt(model.mass_matrix(q), jacobian)      # the pinned foot's KKT matrix, as at impact
        rhs = ca.vertcat(ca.DM(model.B) @ u - model.bias(q, dq), -model.stance_drift(q, dq))
        solution = ca.solve(kkt, rhs)
        return ca.vertcat(dq, solution[:n]), solution[n:]

    k1, force = accelerations(x)
    k2, _ = accelerations(x + 0.5 * h * k1)
    k3, _ = accelerations(x + 0.5 * h * k2)
    k4, _ = accelerations(x + h * k3)
    step = x + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    tick = ca.Function("stance_tick", [x, u, h], [step, force, model.stance_foot(x[:n]), model.swing_foot(step[:n])])
    swing = ca.Function("swing_foot", [x], [model.swing_foot(x[:n])])
    return tick, swing


class HybridEngine(PlanarZeroDynamics):
    """The exact hybrid model of a planar biped (see the module docstring)."""

    name = "hybrid"

    def __init__(self, gait, terrain: Terrain, *, model: PlanarBipedModel | None = None, friction: float = FRICTION):
        from hzd_core.hybrid import swing_foot_impact
        from hzd_core.impact import PlasticImpact

        self.robot = robots.robot(gait.robot)
        self.model = model or planar_model(gait.robot)
        self.profile = TerrainProfile(terrain)
        self.friction = friction
        self._tick, self._swing_foot = _stance_functions(self.model)
        self._impact = swing_foot_impact(self.model).function
        # a push is the plastic impact of the (already planted) stance foot: the same projection
        self._stance_projection = PlasticImpact(self.model.mass_matrix, self.model.stance_jacobian,
                                                name="stance_projection").function
        self.n = self.model.n
        self.relabel = np.asarray(self.model.relabel)
        self._relabel_state = np.kron(np.eye(2), self.relabel)
        self._relabel_joints = self.relabel[np.ix_(self.model.actuated_index, self.model.actuated_index)]
        q = np.asarray(gait.post_impact_q, dtype=float).copy()
        q[1] += terrain.height(0.0) - float(self.model.stance_foot(q)[1])   # stance foot on the ground
        self.x = np.concatenate([q, np.asarray(gait.post_impact_dq, dtype=float)])
        self.stance = 0          # 0: right foot pinned, 1: left foot
        self.time = 0.0
        self.impacted = False    # an impact happened during the last advance()
        self.impacts = 0
        self.contact_violation_ticks = 0   # ticks where the pinned foot would pull or slip (diagnostic)
        self._violating_ticks = 0
        self._guard_armed = False
        self._clearance: float | None = None   # swing-foot clearance of the current state, when known
        self._failure: str | None = None

    # ------------------------------------------------------------ frames
    def to_stance_frame(self, x: np.ndarray) -> np.ndarray:
        """The state in the frame whose right leg is the stance leg (the model's single domain); an involution."""
        return x if self.stance == 0 else self._relabel_state @ x

    def _torque_to_stance_frame(self, torque: np.ndarray) -> np.ndarray:
        return torque if self.stance == 0 else self._relabel_joints @ torque

    def state(self):
        contact = np.array([self.stance == 0, self.stance == 1])
        return self.x[:self.n].copy(), self.x[self.n:].copy(), contact

    def swing_clearance(self, x: np.ndarray | None = None) -> float:
        """Swing-foot height above the ground under it."""
        foot = np.array(self._swing_foot(self.to_stance_frame(self.x if x is None else x))).ravel()
        return float(foot[1] - self.profile.height(foot[0]))

    # ------------------------------------------------------------ stepping
    def _flow(self, x: np.ndarray, torque_frame: np.ndarray, h: float):
        """RK4 over h from x: (x_next, contact force at x, stance foot at x, swing-foot clearance at x_next)."""
        step, force, stance_foot, swing_foot = self._tick(self.to_stance_frame(x), torque_frame, h)
        swing_foot = np.array(swing_foot).ravel()
        clearance = float(swing_foot[1] - self.profile.height(swing_foot[0]))
        return (self.to_stance_frame(np.array(step).ravel()), np.array(force).ravel(),
                np.array(stance_foot).ravel(), clearance)

    def advance(self, torque: np.ndarray) -> None:
        self.impacted = False
        if self._failure is not None:
            return
        torque = np.asarray(torque, dtype=float)
        remaining = CONTROL_PERIOD
        before = self._clearance if self._clearance is not None else self.swing_clearance()
        torque_frame = self._torque_to_stance_frame(torque)
        candidate, force, stance_foot, after = self._flow(self.x, torque_frame, remaining)
        self._check_stance_force(force, stance_foot)
        if self._guard_armed and before > 0.0 and after <= 0.0:
            if after < -SINK_LIMIT:
                self._failure = f"swing foot struck the ground {-after * 1e3:.1f} mm deep (the face of a step)"
                self.x, self.time = candidate, self.time + remaining
                return
            fraction = self._locate_guard(torque_frame, remaining, before, after)
            self.x = self._flow(self.x, torque_frame, fraction)[0]
            self.time += fraction
            remaining -= fraction
            self._apply_impact()
            if self._failure is not None:
                return
            # the rest of the tick in the new domain (same held torque); no second impact in one tick
            torque_frame = self._torque_to_stance_frame(torque)
            candidate, _, _, after = self._flow(self.x, torque_frame, remaining)
        self.x, self.time, self._clearance = candidate, self.time + remaining, after
        self._guard_armed = self._guard_armed or after > GUARD_ARMING_HEIGHT
        if after < -SINK_LIMIT:
            self._failure = f"swing foot {-after * 1e3:.1f} mm into the ground (scuffing)"

    def _locate_guard(self, torque_frame, period, h_start, h_end) -> float:
        """Time in [0, period] where the swing foot meets the ground: Illinois regula falsi on the RK4
        step length (plain regula falsi can stall on one side, which would make the impact state, and
        finite differences of the step-to-step map, inaccurate)."""
        low, high, h_low, h_high = 0.0, period, h_start, h_end
        side = 0
        s = high
        for _ in range(EVENT_ITERATIONS):
            s = (low * h_high - high * h_low) / (h_high - h_low)
            h_mid = self._flow(self.x, torque_frame, s)[3]
            if abs(h_mid) < EVENT_TOLERANCE or high - low < 1e-15:
                return s
            if h_mid > 0:
                low, h_low = s, h_mid
                if side == 1:
                    h_high *= 0.5
                side = 1
            else:
                high, h_high = s, h_mid
                if side == -1:
                    h_low *= 0.5
                side = -1
        return s

    def _apply_impact(self) -> None:
        x_frame = self.to_stance_frame(self.x)
        q, dq = x_frame[:self.n], x_frame[self.n:]
        dq_plus, impulse = (np.array(value).ravel() for value in self._impact(q, dq))
        if impulse[1] <= 0.0:
            self._failure = f"impact impulse pulls on the ground ({impulse[1]:.3g} N s)"
            return
        physical = dq_plus if self.stance == 0 else self.relabel @ dq_plus
        self.x = np.concatenate([self.x[:self.n], physical])
        self.stance = 1 - self.stance
        self._clearance = None
        self._guard_armed = False
        self._violating_ticks = 0
        self.impacted = True
        self.impacts += 1

    def _check_stance_force(self, force: np.ndarray, stance_foot: np.ndarray) -> None:
        angle = np.arctan(self.profile.slope(float(stance_foot[0])))
        normal = -np.sin(angle) * force[0] + np.cos(angle) * force[1]
        tangential = np.cos(angle) * force[0] + np.sin(angle) * force[1]
        problem = None
        if normal <= 0.0:
            problem = f"stance foot lifts off (normal force {normal:.1f} N)"
        elif abs(tangential) > self.friction * normal:
            problem = f"stance foot slips (|f_t| / f_n = {abs(tangential) / normal:.2f} > mu = {self.friction})"
        # A gait planned with the normal force at its bound (0 N) grazes lift-off: a few ticks of a slightly
        # negative force under the 1 kHz zero-order hold are not a fall; a sustained violation is.
        self._violating_ticks = self._violating_ticks + 1 if problem else 0
        self.contact_violation_ticks += bool(problem)
        if self._violating_ticks >= UNILATERAL_GRACE_TICKS:
            self._failure = f"{problem} for {self._violating_ticks} ms"

    def push(self, base_velocity) -> None:
        """Add a base velocity, then the plastic projection onto the pinned stance foot."""
        x_frame = self.to_stance_frame(self.x).copy()
        dq = x_frame[self.n:].copy()
        dq[:3] += np.asarray(base_velocity, dtype=float)
        x_frame[self.n:] = self.project_velocity(x_frame[:self.n], dq)
        self.x = self.to_stance_frame(x_frame)
        self._clearance = None

    def project_velocity(self, q_frame: np.ndarray, dq_frame: np.ndarray) -> np.ndarray:
        """The velocity nearest (kinetic-energy metric) to ``dq`` with the stance foot at rest (stance frame):
        the plastic impact of the stance foot."""
        return np.array(self._stance_projection(q_frame, dq_frame)[0]).ravel()

    def failure(self) -> str | None:
        return self._failure or planar_fallen(self.x[:self.n], self.profile)


# ---------------------------------------------------------------------- Atalante (MuJoCo)
class AtalanteEngine:
    """The Atalante exoskeleton (with a wearer model if the gait names one) in MuJoCo, flat ground.

    Failure = the whole-body COM below 0.4 m (the paper's criterion; half its standing height for a robot
    whose COM stands below 0.8 m: :attr:`hzd_core.flat_foot.mujoco.FlatFootMujocoSim.fall_height`). The
    zero-dynamics coordinates are the pelvis' forward position and velocity relative to the stance sole (the
    paper's ``p_torso``), as the exoskeleton's gaits use a time phase.
    """

    name = "mujoco"

    def __init__(self, gait, terrain: Terrain):
        from hzd_core.atalante.model import build_model
        from hzd_core.flat_foot.mujoco import FlatFootMujocoSim

        if terrain.kind != "flat":
            raise ValueError("the Atalante simulation has flat ground only (the paper's exoskeleton study)")
        self.robot = robots.robot(gait.robot)
        subject = (gait.targets or {}).get("subject")
        if isinstance(subject, dict):
            from hzd_core.human import HumanSubject

            subject = HumanSubject.from_mapping(subject)
        # a wearer is the exoskeleton's; any other flat-foot robot is its registered model
        self.sim = FlatFootMujocoSim(build_model(subject) if subject else self.robot.build_model())
        self.profile = TerrainProfile(terrain)
        self.substeps = max(1, int(round(CONTROL_PERIOD / self.sim.timestep)))
        self.sim.reset(np.asarray(gait.post_impact_q, dtype=float), np.asarray(gait.post_impact_dq, dtype=float))
        self.impacted = False

    @property
    def time(self) -> float:
        return self.sim.time

    def state(self):
        return self.sim.q, self.sim.dq, self.sim.foot_contacts()

    @property
    def mjmodel(self):
        return self.sim.mjmodel

    def advance(self, torque: np.ndarray) -> None:
        self.sim.step(np.asarray(torque, dtype=float), steps=self.substeps)

    def physics_step(self, torque: np.ndarray) -> None:
        self.sim.step(np.asarray(torque, dtype=float), steps=1)

    def push(self, base_velocity) -> None:
        dx, dz, dpitch = base_velocity     # planar push: forward, up, pitch (qvel order x y z roll pitch yaw)
        self.sim.data.qvel[[0, 2, 4]] += (dx, dz, dpitch)

    def zero_dynamics(self, q, dq, mirrored: bool) -> tuple[float, float]:
        stance = self.sim.foot_bodies[1 if mirrored else 0]
        return float(q[0] - self.sim.data.xpos[stance][0]), float(dq[0])

    def failure(self) -> str | None:
        height, fall = float(self.sim.center_of_mass()[2]), self.sim.fall_height
        if height < fall:
            return f"fell: COM {height:.2f} m high (< {fall:.2g} m)"
        return None


def make_engine(engine: str, gait, terrain):
    """The evaluation engine ``engine`` of the gait's robot (its registry descriptor's engines)."""
    terrain = parse_terrain(terrain)
    return robots.robot(gait.robot).engine(engine)(gait, terrain)
