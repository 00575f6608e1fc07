"""The Atalante-like exoskeleton (human inside or empty) in MuJoCo, from the same numbers.

The MJCF is written from :class:`hzd_core.flat_foot.model.FlatFootModel`'s body tree, the
same one the Pinocchio model is built from:

* the floating base is six joints of the pelvis body, in order slide x, y, z, hinge x, y, z,
  all at the pelvis frame's origin; MuJoCo composes a body's joints in order, each about the
  already-moved frame, which is the model's intrinsic X-Y'-Z'' convention. So ``qpos`` IS the
  model's ``q`` (18, no quaternion) and ``qvel`` is ``dq``;
* every other body carries its combined (exoskeleton + human segment) mass, COM and inertia as
  an explicit ``<inertial>``; geoms add no mass;
* each foot is a box under the sole (bottom face = the sole plane, the model's contact frames
  are sites at its 4 corners and centre), a point foot a small sphere resting on its contact point;
  the feet collide with the floor and each other; the pelvis (box) and the thighs and shanks
  (capsules) collide with the floor only, so a fall ends on the ground (collision bits: feet 1/1,
  body 2/0, floor 1/3);
* armature of each actuated joint = reflected rotor inertia; torque actuators clamped to the
  joint's torque limit. The drivers' current -> torque conversion lives in the driver
  (``atalante_driver``), not here.

``build_flat_foot_mjcf`` returns the text; :class:`FlatFootMujocoSim` owns a compiled model
(immutable) and its ``MjData`` (the mutable state).
"""

from __future__ import annotations

import functools

import mujoco
import numpy as np

from hzd_core.flat_foot.model import FlatFootModel

DEFAULT_TIMESTEP = 0.001     # s: one physics step per 1 kHz control tick
# Contact softness (MuJoCo solref: time constant, damping ratio). ASSUMPTION: a stiff rubber sole.
CONTACT_SOLREF = (0.005, 1.0)
CONTACT_FORCE_THRESHOLD = 20.0   # N of normal force on a foot to call it "in contact"
CONTACT_WEIGHT_FRACTION = 0.25   # of the robot's weight, where that is less (a 1.25 kg robot weighs 12 N)
FALL_COM_HEIGHT = 0.4            # m: the paper's failure criterion (COM height below 0.4 m)
FALL_STANDING_FRACTION = 0.5     # of the standing COM height, where that is lower (a robot shorter than a person)
POINT_FOOT_RADIUS = 0.005        # m: a point foot's sphere (ASSUMPTION: small, so its rolling moves the contact
                                 # by at most ~3 mm at the legs' angles)
VISUAL_RADIUS = {"thigh": 0.04, "shank": 0.035}    # m: thigh/shank capsules (visual and floor collision)
CAPSULE_FRACTION = 0.15          # the capsules' radius at most this fraction of the segment's length


def build_flat_foot_mjcf(model: FlatFootModel, *, timestep: float = DEFAULT_TIMESTEP, floor: bool = True) -> str:
    """MJCF text of ``model`` (exoskeleton with its subject), standing on a flat floor if ``floor``."""
    if not 0.0 < timestep <= 0.002:
        raise ValueError(f"timestep must be in (0, 2 ms], got {timestep}")
    friction = float(model.parameters["contact"]["friction_coefficient"])
    children: dict[str, list] = {}
    for body in model.bodies:
        children.setdefault(body.parent, []).append(body)
    pelvis = next(body for body in model.bodies if body.name == "pelvis")
    floor_geom = (f'<geom name="floor" type="plane" size="0 0 0.05" friction="{friction} 0.005 0.0001" '
                  f'contype="1" conaffinity="3" solref="{CONTACT_SOLREF[0]} {CONTACT_SOLREF[1]}"/>') if floor else ""
    actuators = "\n    ".join(
        f'<motor name="{actuator.joint}" joint="{actuator.joint}" gear="1" ctrllimited="true" '
        f'ctrlrange="{-actuator.torque!r} {actuator.torque!r}"/>' for actuator in model.actuators
    )
    return f"""<mujoco model="{model.name}">
  <compiler angle="radian" inertiafromgeom="false" autolimits="true"/>
  <option timestep="{timestep!r}" gravity="0 0 {-model.gravity!r}" integrator="implicitfast"/>
  <default>
    <default class="visual"><geom contype="0" conaffinity="0" group="1" rgba="0.6 0.6 0.7 1"/></default>
    <default class="body"><geom contype="2" conaffinity="0" condim="3" group="1" rgba="0.6 0.6 0.7 1"/></default>
    <default class="sole"><geom contype="1" conaffinity="1" condim="3" friction="{friction} 0.005 0.0001"
      solref="{CONTACT_SOLREF[0]} {CONTACT_SOLREF[1]}" rgba="0.2 0.2 0.2 1"/></default>
  </default>
  <worldbody>
    {floor_geom}
    <body name="pelvis" pos="0 0 0">
      <joint name="x" type="slide" axis="1 0 0" limited="false"/>
      <joint name="y" type="slide" axis="0 1 0" limited="false"/>
      <joint name="z" type="slide" axis="0 0 1" limited="false"/>
      <joint name="roll" type="hinge" axis="1 0 0" limited="false"/>
      <joint name="pitch" type="hinge" axis="0 1 0" limited="false"/>
      <joint name="yaw" type="hinge" axis="0 0 1" limited="false"/>
      {_inertial(pelvis)}
      <geom name="pelvis" class="body" type="box" size="0.1 0.15 0.2" pos="-0.06 0 0.2"/>
{"".join(_body_xml(model, child, children, depth=3) for child in children.get("pelvis", []))}
    </body>
  </worldbody>
  <actuator>
    {actuators}
  </actuator>
</mujoco>
"""


def _body_xml(model: FlatFootModel, body, children: dict, *, depth: int) -> str:
    pad = "  " * depth
    if body.joint_type == "fixed":
        return f'{pad}<site name="{body.name}" pos="{_vector(body.joint_origin)}" size="0.01"/>\n'
    actuator = next(actuator for actuator in model.actuators if actuator.joint == body.joint)
    low, high = body.limits
    lines = [
        f'{pad}<body name="{body.name}" pos="{_vector(body.joint_origin)}">',
        f'{pad}  <joint name="{body.joint}" type="hinge" axis="{_vector(body.axis)}" '
        f'armature="{actuator.armature!r}" limited="true" range="{low!r} {high!r}"/>',
        f"{pad}  {_inertial(body)}",
    ]
    lines += [f"{pad}  {geom}" for geom in _geoms(model, body)]
    text = "\n".join(lines) + "\n"
    for child in children.get(body.name, []):
        text += _body_xml(model, child, children, depth=depth + 1)
    return text + f"{pad}</body>\n"


def _geoms(model: FlatFootModel, body) -> list[str]:
    segment = body.name.split("_", 1)[1]
    geoms = []
    leg = body.name.split("_", 1)[0]
    on_foot = body.name == foot_body(model, leg)
    on_point = on_foot and model.foot == "point"
    if segment in VISUAL_RADIUS:
        length = model.segment_lengths[segment]
        radius = min(VISUAL_RADIUS[segment], CAPSULE_FRACTION * length)     # a small robot's legs are thin
        # a capsule that reached the foot point would stand on the floor in its place: it ends two radii above
        reach = length - 2.0 * radius if on_point else length
        geoms.append(f'<geom name="{body.name}" class="body" type="capsule" fromto="0 0 0 0 0 {-reach!r}" '
                     f'size="{radius!r}"/>')
    if not on_foot:
        return geoms
    if on_point:
        x, y, z = next(child.joint_origin for child in model.bodies if child.name == f"{leg}_sole")
        return [*geoms, f'<geom name="{leg}_foot_point" class="sole" type="sphere" size="{POINT_FOOT_RADIUS!r}" '
                        f'pos="{_vector((x, y, z + POINT_FOOT_RADIUS))}"/>']
    sole = model.sole
    x, y, z = sole["centre"]
    half = (0.5 * sole["length"], 0.5 * sole["width"], 0.5 * sole["thickness"])
    return [*geoms, f'<geom name="{body.name}" class="sole" type="box" size="{_vector(half)}" '
                    f'pos="{_vector((x, y, z + half[2]))}"/>']


def foot_body(model: FlatFootModel, leg: str) -> str:
    """The body that carries a leg's contact frames (a flat sole's foot, a point foot's shank)."""
    return next(body.parent for body in model.bodies if body.name == f"{leg}_sole")


def _inertial(body) -> str:
    (ixx, ixy, ixz), (_, iyy, iyz), (_, _, izz) = body.inertia
    return (f'<inertial pos="{_vector(body.com)}" mass="{body.mass!r}" '
            f'fullinertia="{ixx!r} {iyy!r} {izz!r} {ixy!r} {ixz!r} {iyz!r}"/>')


def _vector(values) -> str:
    return " ".join(repr(float(value)) for value in values)


class FlatFootMujocoSim:
    """A compiled flat-foot biped (``mjmodel``, immutable) and its state (``data``).

    ``q``/``dq`` are the model's coordinates (qpos/qvel directly); ``torque`` is the joint torques in the
    model's actuated order.
    """

    def __init__(self, model: FlatFootModel, *, timestep: float = DEFAULT_TIMESTEP):
        self.model = model
        self.mjmodel = mujoco.MjModel.from_xml_string(build_flat_foot_mjcf(self.model, timestep=timestep))
        self.data = mujoco.MjData(self.mjmodel)
        # the body carrying each leg's contact frames, legs in the model's order
        self.foot_bodies = [self.mjmodel.body(foot_body(model, leg)).id for leg in self.model.parameters["legs"]]
        self.contact_threshold = min(CONTACT_FORCE_THRESHOLD,
                                     CONTACT_WEIGHT_FRACTION * model.total_mass * model.gravity)
        self._floor = self.mjmodel.geom("floor").id
        self.reset()

    @property
    def timestep(self) -> float:
        return float(self.mjmodel.opt.timestep)

    def reset(self, q: np.ndarray | None = None, dq: np.ndarray | None = None) -> None:
        """Standing posture by default; soles resting on the floor."""
        mujoco.mj_resetData(self.mjmodel, self.data)
        self.data.qpos[:] = self.model.standing_configuration() if q is None else q
        self.data.qvel[:] = 0.0 if dq is None else dq
        mujoco.mj_forward(self.mjmodel, self.data)

    def step(self, torque: np.ndarray, steps: int = 1) -> None:
        self.data.ctrl[:] = torque
        for _ in range(steps):
            mujoco.mj_step(self.mjmodel, self.data)

    @property
    def time(self) -> float:
        return float(self.data.time)

    @property
    def q(self) -> np.ndarray:
        return self.data.qpos.copy()

    @property
    def dq(self) -> np.ndarray:
        return self.data.qvel.copy()

    def center_of_mass(self) -> np.ndarray:
        return self.data.subtree_com[self.mjmodel.body("pelvis").id].copy()

    @functools.cached_property
    def fall_height(self) -> float:
        """The COM height below which the robot has fallen: the paper's 0.4 m, or half the standing COM height of
        a robot whose COM stands lower than 0.8 m."""
        data = mujoco.MjData(self.mjmodel)
        data.qpos[:] = self.model.standing_configuration()
        mujoco.mj_forward(self.mjmodel, data)
        standing = float(data.subtree_com[self.mjmodel.body("pelvis").id][2])
        return min(FALL_COM_HEIGHT, FALL_STANDING_FRACTION * standing)

    def has_fallen(self, threshold: float | None = None) -> bool:
        """The paper's failure test: the whole-body COM below ``threshold`` (m; default :attr:`fall_height`)."""
        return bool(self.center_of_mass()[2] < (self.fall_height if threshold is None else threshold))

    def foot_normal_forces(self) -> np.ndarray:
        """Floor normal force on each foot (N), legs in the model's order."""
        forces = np.zeros(len(self.foot_bodies))
        wrench = np.zeros(6)
        for index in range(self.data.ncon):
            contact = self.data.contact[index]
            geoms = (contact.geom1, contact.geom2)
            if self._floor not in geoms:
                continue
            other = geoms[1] if geoms[0] == self._floor else geoms[0]
            body = self.mjmodel.geom_bodyid[other]
            if body in self.foot_bodies:
                mujoco.mj_contactForce(self.mjmodel, self.data, index, wrench)
                forces[self.foot_bodies.index(body)] += abs(wrench[0])
        return forces

    def foot_contacts(self) -> np.ndarray:
        return self.foot_normal_forces() > self.contact_threshold
