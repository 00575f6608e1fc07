"""A planar point-foot biped in MuJoCo, generated from its parameter file (AMBER-3M's ``models/amber3m.yaml`` by
default).

The simulated robot is the same planar model the planner and controller use:

* the boom is modelled as three joints of the torso, whose frame sits at the hip joint:
  slide x, slide z, hinge pitch (about +y), so ``qpos`` IS the model's
  ``q = (x, z, pitch, q_hipR, q_kneeR, q_hipL, q_kneeL)``, and ``qvel`` is ``dq``;
* every hinge turns about +y (positive carries +z toward +x), which gives the yaml's sign
  conventions: positive hip swings the thigh back, positive knee flexes;
* both legs hang from the hip in the x-z plane; the feet touch the ground, and so do the torso and
  the knees of a fallen robot (so a fall ends on the ground, not through it); no self-collision;
* point feet are small spheres whose lowest point is the model's foot point when the shin is
  vertical (the sphere centre sits ``FOOT_RADIUS`` above it along the shin);
* armature of each actuated joint = reflected rotor inertia ``gear_ratio^2 * rotor_inertia``;
* torque actuators on the four joints, clamped to +-``limits.torque`` (60 N m);
* the boom itself adds no mass (ASSUMPTION: the yaml gives none).

``build_planar_mjcf`` returns the MJCF text; :class:`PlanarMujocoSim` owns a compiled model
(immutable) and its ``MjData`` (the mutable state).
"""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np
import yaml

from hzd_core.models import MODEL_FILES
from hzd_core.robots import DEFAULT_ROBOT
from hzd_core.sim.terrain import Terrain, parse_terrain

DEFAULT_MODEL_FILE = MODEL_FILES[DEFAULT_ROBOT]
FOOT_RADIUS = 0.01          # m: the "point" foot's sphere
KNEE_RADIUS = 0.03          # m: knee collision sphere (only a fallen robot touches the ground there)
DEFAULT_FRICTION = 0.8      # ground-foot Coulomb friction (the planner assumes 0.6)
DEFAULT_TIMESTEP = 0.0005   # s: two physics steps per 1 kHz control tick
# Contact softness: time constant and damping ratio (MuJoCo solref). 4 ms keeps the
# standing penetration around a millimetre and is stable at the default timestep.
CONTACT_SOLREF = (0.004, 1.0)
LEGS = ("R", "L")           # right leg first: the model's coordinate order
FOOT_NAMES = ("right_foot", "left_foot")


def load_planar_parameters(model_file: str | Path = DEFAULT_MODEL_FILE) -> dict:
    with open(model_file) as handle:
        return yaml.safe_load(handle)


def build_planar_mjcf(parameters: dict | None = None, *, terrain: Terrain | str | None = None,
                     timestep: float = DEFAULT_TIMESTEP, friction: float = DEFAULT_FRICTION) -> str:
    """The MJCF text of the planar biped of ``parameters`` (default AMBER-3M's) on ``terrain``."""
    p = load_planar_parameters() if parameters is None else parameters
    terrain = parse_terrain(terrain)
    if not 0.0 < timestep <= 0.002:
        raise ValueError(f"timestep must be in (0, 2 ms], got {timestep}")
    if not 0.0 < friction <= 2.0:
        raise ValueError(f"friction must be in (0, 2], got {friction}")
    torso, thigh, shin = p["torso"], p["thigh"], p["shin"]
    transmission = p["transmission"]
    armature = transmission["gear_ratio"] ** 2 * transmission["rotor_inertia"]
    torque_limit = float(p["limits"]["torque"])
    position_limits = p["limits"]["position"]
    solref = f"{CONTACT_SOLREF[0]} {CONTACT_SOLREF[1]}"

    def leg(side: str) -> str:
        hip_range = position_limits[f"q_hip{side}"]
        knee_range = position_limits[f"q_knee{side}"]
        foot_name = FOOT_NAMES[LEGS.index(side)]
        return f"""
      <body name="thigh_{side}" pos="0 0 0">
        <joint name="q_hip{side}" type="hinge" axis="0 1 0" armature="{armature:.9g}"
               limited="true" range="{hip_range[0]} {hip_range[1]}"/>
        <inertial pos="0 0 {-thigh['com_below_hip']}" mass="{thigh['mass']}"
                  diaginertia="{_inertia(thigh)}"/>
        <geom class="visual" type="capsule" fromto="0 0 0 0 0 {-thigh['length']}" size="0.02"/>
        <body name="shin_{side}" pos="0 0 {-thigh['length']}">
          <geom name="knee_{side}" class="body_collision" type="sphere" size="{KNEE_RADIUS}"/>
          <joint name="q_knee{side}" type="hinge" axis="0 1 0" armature="{armature:.9g}"
                 limited="true" range="{knee_range[0]} {knee_range[1]}"/>
          <inertial pos="0 0 {-shin['com_below_knee']}" mass="{shin['mass']}" diaginertia="{_inertia(shin)}"/>
          <geom class="visual" type="capsule" fromto="0 0 0 0 0 {-shin['length'] + FOOT_RADIUS}" size="0.015"/>
          <geom name="{foot_name}" class="foot" type="sphere" size="{FOOT_RADIUS}"
                pos="0 0 {-shin['length'] + FOOT_RADIUS}"/>
          <site name="{foot_name}_point" pos="0 0 {-shin['length']}"/>
        </body>
      </body>"""

    motors = "\n".join(
        f'    <motor name="{name}" joint="{name}" gear="1" ctrllimited="true" '
        f'ctrlrange="{-torque_limit} {torque_limit}"/>'
        for name in p["actuated"]
    )
    return f"""<mujoco model="{p['name']}">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="{timestep}" gravity="0 0 {-p['gravity']}" integrator="Euler"/>
  <default>
    <geom contype="0" conaffinity="0"/>
    <default class="visual"><geom group="1" mass="0" density="0" rgba="0.6 0.6 0.7 1"/></default>
    <default class="foot">
      <geom group="2" contype="2" conaffinity="1" condim="3" mass="0" density="0" friction="{friction} 0.005 0.0001"
            solref="{solref}" rgba="0.2 0.2 0.2 1"/>
    </default>
    <default class="body_collision">
      <geom group="3" contype="2" conaffinity="1" condim="3" mass="0" density="0" friction="{friction} 0.005 0.0001"
            solref="{solref}" rgba="0.8 0.3 0.3 0.3"/>
    </default>
    <default class="ground"><geom contype="1" conaffinity="1" condim="3" solref="{solref}" rgba="0.5 0.6 0.5 1"/>
    </default>
  </default>
  <worldbody>
{terrain.mjcf_geoms(friction=friction, geom_class_attributes='class="ground"')}
    <body name="torso" pos="0 0 0">
      <joint name="x" type="slide" axis="1 0 0"/>
      <joint name="z" type="slide" axis="0 0 1"/>
      <joint name="pitch" type="hinge" axis="0 1 0"/>
      <inertial pos="0 0 {torso['com_above_hip']}" mass="{torso['mass']}" diaginertia="{_inertia(torso)}"/>
      <geom class="visual" type="box" pos="0 0 {torso['com_above_hip']}" size="0.08 0.1 0.2"/>
      <geom name="torso" class="body_collision" type="box" pos="0 0 {torso['com_above_hip']}" size="0.08 0.1 0.2"/>
      <site name="hip" pos="0 0 0"/>
{leg('R')}
{leg('L')}
    </body>
  </worldbody>
  <actuator>
{motors}
  </actuator>
</mujoco>
"""


def _inertia(link: dict) -> str:
    # Planar model: only I_yy matters (no joint turns about x or z). The other two axes get the
    # same value so the inertia is physically valid.
    value = float(link["inertia_yy"])
    return f"{value} {value} {value}"


class PlanarMujocoSim:
    """A planar biped simulated in MuJoCo. ``q``/``dq`` in the model's coordinate order.

    ``model`` is the compiled (treat as immutable) ``MjModel``; ``data`` holds the state.
    """

    def __init__(self, *, terrain: Terrain | str | None = None, timestep: float = DEFAULT_TIMESTEP,
                 friction: float = DEFAULT_FRICTION, model_file: str | Path = DEFAULT_MODEL_FILE):
        self.parameters = load_planar_parameters(model_file)
        self.terrain = parse_terrain(terrain)
        self.mjcf = build_planar_mjcf(self.parameters, terrain=self.terrain, timestep=timestep, friction=friction)
        self.model = mujoco.MjModel.from_xml_string(self.mjcf)
        self.data = mujoco.MjData(self.model)
        self.coordinate_names = list(self.parameters["coordinates"])
        self.joint_names = list(self.parameters["actuated"])
        self.torque_limit = float(self.parameters["limits"]["torque"])
        self._check_layout()
        self._foot_geoms = np.array([mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_GEOM, name)
                                     for name in FOOT_NAMES])
        self._foot_sites = [mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_SITE, f"{name}_point")
                            for name in FOOT_NAMES]
        self.reset()

    def _check_layout(self) -> None:
        """qpos must be q: one scalar joint per coordinate, in the yaml's order."""
        names = [mujoco.mj_id2name(self.model, mujoco.mjtObj.mjOBJ_JOINT, j) for j in range(self.model.njnt)]
        if names != self.coordinate_names or self.model.nq != len(names) or self.model.nv != len(names):
            raise RuntimeError(f"MuJoCo joints {names} do not match the model coordinates {self.coordinate_names}")

    # ------------------------------------------------------------ state
    @property
    def time(self) -> float:
        return float(self.data.time)

    @property
    def timestep(self) -> float:
        return float(self.model.opt.timestep)

    def reset(self, q=None, dq=None) -> None:
        """Set the state (default: standing straight with the feet on flat ground at x = 0); time = 0."""
        mujoco.mj_resetData(self.model, self.data)
        n = self.model.nq
        if q is None:
            q = self.standing_configuration()
        q = _vector(q, n, "q")
        dq = np.zeros(n) if dq is None else _vector(dq, n, "dq")
        self.data.qpos[:] = q
        self.data.qvel[:] = dq
        mujoco.mj_forward(self.model, self.data)

    def standing_configuration(self) -> np.ndarray:
        """Straight legs, upright torso, feet on the ground below the hip at x = 0."""
        leg_length = self.parameters["thigh"]["length"] + self.parameters["shin"]["length"]
        q = np.zeros(self.model.nq)
        q[1] = leg_length + self.terrain.height(0.0)
        return q

    def place_on_ground(self, q) -> np.ndarray:
        """q moved vertically so that the foot nearest the ground touches it (the other stays above)."""
        q = _vector(q, self.model.nq, "q").copy()
        scratch = mujoco.MjData(self.model)
        scratch.qpos[:] = q
        mujoco.mj_kinematics(self.model, scratch)
        clearances = [scratch.site_xpos[site][2] - self.terrain.height(scratch.site_xpos[site][0])
                      for site in self._foot_sites]
        q[1] -= min(clearances)
        return q

    def state(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(q, dq, contact): copies; contact is [right_foot, left_foot] touching the ground."""
        return self.data.qpos.copy(), self.data.qvel.copy(), self.foot_contacts()

    def foot_contacts(self) -> np.ndarray:
        """[right, left]: the foot has at least one active contact (only feet and ground collide)."""
        geoms = self.data.contact.geom          # (ncon, 2) array view: no per-contact Python objects
        # a broadcast compare, not np.isin: this runs every 1 kHz tick of the simulated board, and
        # isin's set machinery cost 40-70 us of its ~110 us STATE packet on a handful of contacts
        return (geoms.reshape(-1, 1) == self._foot_geoms).any(axis=0)

    def foot_positions(self) -> np.ndarray:
        """World (x, z) of the model's foot points, [right, left] (2 x 2)."""
        return np.array([self.data.site_xpos[site][[0, 2]] for site in self._foot_sites])

    def mass_matrix(self, q=None) -> np.ndarray:
        """The joint-space inertia matrix (armature included) at q (default: the current q)."""
        data = self.data
        if q is not None:
            data = mujoco.MjData(self.model)
            data.qpos[:] = _vector(q, self.model.nq, "q")
        mujoco.mj_forward(self.model, data)
        matrix = np.zeros((self.model.nv, self.model.nv))
        mujoco.mj_fullM(self.model, data, matrix)
        return matrix

    def total_mass(self) -> float:
        return float(np.sum(self.model.body_mass))

    # ------------------------------------------------------------ stepping
    def step(self, torque, n: int = 1) -> None:
        """Hold joint torques (actuated order, N m; clamped to the limit) for n physics steps."""
        torque = _vector(torque, self.model.nu, "torque")
        if not np.all(np.isfinite(torque)):
            raise ValueError(f"torque must be finite, got {torque}")
        if n < 1:
            raise ValueError(f"n must be at least 1, got {n}")
        self.data.ctrl[:] = np.clip(torque, -self.torque_limit, self.torque_limit)
        for _ in range(n):
            mujoco.mj_step(self.model, self.data)


def _vector(value, size: int, name: str) -> np.ndarray:
    array = np.asarray(value, dtype=float).reshape(-1)
    if array.shape != (size,):
        raise ValueError(f"{name} must have {size} entries, got shape {np.shape(value)}")
    return array
