"""The flat-foot 3D family's model: a floating-base biped on flat soles as one immutable body tree.

A :class:`FlatFootModel` holds the rigid bodies as one neutral kinematic tree, from which both the URDF
(Pinocchio) and the MJCF (MuJoCo, :mod:`hzd_core.flat_foot.mujoco`) are written, so the two simulators see the
same numbers. Its builders: the packaged exoskeleton's (:func:`hzd_core.atalante.model.build_model`, from
``atalante.yaml`` and a wearer) and a robot file's (:func:`hzd_core.flat_foot.robot.flat_foot_model`, from its
URDF).

Floating base: six joints in a chain (prismatic x, y, z, then revolute roll, pitch, yaw, intrinsic X-Y'-Z''),
so nq = nv = 6 + the leg joints, and q, dq are the same vectors in Pinocchio and MuJoCo.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field
from types import MappingProxyType

import numpy as np

from hzd_core import human
from hzd_core.models import urdf_visuals

BASE_COORDINATES = ("x", "y", "z", "roll", "pitch", "yaw")
LATERAL_BASE_COORDINATES = ("y", "roll", "yaw")
MIRRORED_JOINT_TYPES = ("hip_frontal", "hip_transverse", "ankle_frontal")
SOLE_POINTS = ("centre", "front_left", "front_right", "back_left", "back_right")
CONTACT_TYPES = {"flat": "flat_foot", "point": "point_foot_3d"}     # a foot -> its gaits' contact type
AXES = {"x": (1.0, 0.0, 0.0), "y": (0.0, 1.0, 0.0), "z": (0.0, 0.0, 1.0)}
NO_INERTIA = ((0.0,) * 3,) * 3
JOINT_AXES = {"hip_sagittal": "y", "hip_frontal": "x", "hip_transverse": "z",
              "knee": "y", "ankle_sagittal": "y", "ankle_frontal": "x"}
# The exoskeleton segment that each joint moves (its child body).


@dataclass(frozen=True)
class Body:
    """One rigid body of the tree and the joint that connects it to its parent.

    ``joint_origin`` is the joint frame in the parent body's frame (translation only: every
    frame of the tree is parallel to the world frame when q = 0). ``com``/``inertia`` are in
    the body frame (inertia about the COM). A body with ``joint_type='fixed'`` is a frame only.
    """

    name: str
    parent: str | None
    joint: str | None
    joint_type: str                  # 'prismatic', 'revolute', 'fixed' or 'root'
    axis: tuple[float, float, float]
    joint_origin: tuple[float, float, float]
    mass: float
    com: tuple[float, float, float]
    inertia: tuple[tuple[float, ...], ...]
    limits: tuple[float, float] | None = None


@dataclass(frozen=True)
class Actuator:
    """Per actuated joint: limits and transmission (joint-side units)."""

    joint: str
    position: tuple[float, float]
    velocity: float
    torque: float
    gear_ratio: float
    torque_constant: float        # N m per A on the motor side
    max_current: float
    rotor_inertia: float

    @property
    def torque_per_amp(self) -> float:
        """Joint torque per ampere of motor current."""
        return self.gear_ratio * self.torque_constant

    @property
    def armature(self) -> float:
        """Reflected rotor inertia at the joint."""
        return self.rotor_inertia * self.gear_ratio**2


@dataclass(frozen=True)
class FlatFootModel:
    """Immutable: build once, share freely. Pinocchio/MuJoCo data are created by the user."""

    parameters: MappingProxyType
    subject: human.HumanSubject | None
    coordinates: tuple[str, ...]
    actuated: tuple[str, ...]
    bodies: tuple[Body, ...]
    actuators: tuple[Actuator, ...]
    relabel: np.ndarray
    contact_frames: MappingProxyType          # leg -> {point name -> frame name}
    sole: MappingProxyType                    # length, width, centre (in the foot frame), thickness
    segment_lengths: MappingProxyType         # thigh, shank, ankle_height
    human_segments: MappingProxyType = field(default_factory=lambda: MappingProxyType({}))
    model_file: str = ""                          # the parameter file the model was built from (gaits name it)

    # ---------------------------------------------------------------- sizes
    @property
    def name(self) -> str:
        """The robot's name (the registry's, which its gaits carry)."""
        return str(self.parameters["name"])

    @property
    def nq(self) -> int:
        return len(self.coordinates)

    @property
    def contact_type(self) -> str:
        """The ``contact.type`` its gaits carry (the family of checks a receiving side runs on them)."""
        return CONTACT_TYPES[self.foot]

    @property
    def foot(self) -> str:
        """How a foot touches the ground (the parameter file's ``contact.foot``): ``flat``, a sole whose pose the
        stance holds (six constraints, a wrench), or ``point``, a point whose position it holds (three, a force)."""
        return str(self.parameters["contact"].get("foot", "flat"))

    @property
    def total_mass(self) -> float:
        return float(sum(body.mass for body in self.bodies))

    @property
    def gravity(self) -> float:
        return float(self.parameters["gravity"])

    def actuator_array(self, attribute: str) -> np.ndarray:
        """One actuator attribute for the 12 joints, in command order (e.g. 'torque', 'armature')."""
        return np.array([getattr(actuator, attribute) for actuator in self.actuators], dtype=float)

    def standing_configuration(self) -> np.ndarray:
        """Both soles flat on the ground at z = 0, knees slightly bent (yaml ``standing``)."""
        q = np.zeros(self.nq)
        posture = self.parameters["standing"]
        for leg in self.parameters["legs"]:
            for joint_type, angle in posture.items():
                q[self.coordinates.index(f"{leg}_{joint_type}")] = angle
        q[2] = self.standing_height(posture)
        return q

    def place_on_ground(self, q: np.ndarray) -> np.ndarray:
        """``q`` shifted vertically so that the lowest sole corner touches z = 0 (a copy)."""
        import pinocchio as pin

        model = self._kinematics
        data = model.createData()
        q = np.array(q, dtype=float)
        pin.framesForwardKinematics(model, data, q)
        lowest = min(data.oMf[model.getFrameId(frame)].translation[2]
                     for points in self.contact_frames.values() for frame in points.values())
        q[self.coordinates.index("z")] -= lowest
        return q

    @functools.cached_property
    def _kinematics(self):
        return self.pinocchio_model()

    def standing_height(self, posture: dict) -> float:
        """Pelvis height with soles on the ground for a planar (sagittal) posture."""
        hip, knee = posture.get("hip_sagittal", 0.0), posture.get("knee", 0.0)
        thigh, shank = self.segment_lengths["thigh"], self.segment_lengths["shank"]
        # a humanoid's hips sit below its base frame; the exoskeleton's pelvis frame is at the hips
        below = self.segment_lengths.get("hip_below_base", 0.0)
        return thigh * np.cos(hip) + shank * np.cos(hip + knee) + self.segment_lengths["ankle_height"] + below

    # ---------------------------------------------------------------- descriptions
    @functools.cached_property
    def urdf(self) -> str:
        return _urdf(self)

    def pinocchio_model(self):
        """A fresh pinocchio.Model: 18 joints in the coordinates' order, armature set, sole frames.

        Built directly from the body tree (Pinocchio's URDF parser would order the legs
        alphabetically: left before right); ``pinocchio.buildModelFromXML(model.urdf)`` gives
        the same bodies with the legs' coordinates swapped in order.
        """
        import pinocchio as pin

        model = pin.Model()
        model.name = self.name
        model.gravity.linear = np.array([0.0, 0.0, -self.gravity])
        joint_of = {"world": 0}
        frame_of = {"world": 0}
        armature = {actuator.joint: actuator.armature for actuator in self.actuators}
        joint_models = {("prismatic", "x"): pin.JointModelPX, ("prismatic", "y"): pin.JointModelPY,
                        ("prismatic", "z"): pin.JointModelPZ, ("revolute", "x"): pin.JointModelRX,
                        ("revolute", "y"): pin.JointModelRY, ("revolute", "z"): pin.JointModelRZ}
        for body in self.bodies[1:]:
            placement = pin.SE3(np.eye(3), np.array(body.joint_origin))
            parent_joint = joint_of[body.parent]
            if body.joint_type == "fixed":
                frame = pin.Frame(body.name, parent_joint, frame_of[body.parent], placement, pin.FrameType.OP_FRAME)
                frame_of[body.name] = model.addFrame(frame)
                joint_of[body.name] = parent_joint
                continue
            axis = "xyz"[int(np.argmax(body.axis))]
            low, high = body.limits if body.limits is not None else (-1e3, 1e3)
            effort = next((a.torque for a in self.actuators if a.joint == body.joint), 0.0)
            velocity = next((a.velocity for a in self.actuators if a.joint == body.joint), 1e3)
            joint_id = model.addJoint(parent_joint, joint_models[(body.joint_type, axis)](), placement, body.joint,
                                      np.array([effort]), np.array([velocity]), np.array([low]), np.array([high]))
            model.appendBodyToJoint(joint_id, pin.Inertia(body.mass, np.array(body.com), np.array(body.inertia)),
                                    pin.SE3.Identity())
            frame_of[body.name] = model.addBodyFrame(body.name, joint_id, pin.SE3.Identity(), frame_of[body.parent])
            joint_of[body.name] = joint_id
        model.armature = np.array([armature.get(name, 0.0) for name in model.names[1:]])
        if list(model.names)[1:] != list(self.coordinates):
            raise RuntimeError(f"Pinocchio joint order {list(model.names)[1:]} differs from the coordinates")
        return model


def contact_frame_map(legs) -> MappingProxyType:
    """leg -> {sole point -> contact frame name}, read-only."""
    return MappingProxyType({leg: MappingProxyType({point: sole_frame_name(leg, point) for point in SOLE_POINTS})
                             for leg in legs})


def sole_frame_name(leg: str, point: str) -> str:
    """'right_sole' for the sole centre, 'right_sole_front_left' for a corner."""
    return f"{leg}_sole" if point == "centre" else f"{leg}_sole_{point}"


def relabel_matrix(coordinates) -> np.ndarray:
    """R: swap the legs, negate frontal/transverse joints and the lateral base coordinates.

    It maps a configuration to its mirror image in the sagittal (x-z) plane with legs renamed;
    R @ R = I.
    """
    coordinates = list(coordinates)
    size = len(coordinates)
    matrix = np.zeros((size, size))
    for row, name in enumerate(coordinates):
        if name in BASE_COORDINATES:
            matrix[row, row] = -1.0 if name in LATERAL_BASE_COORDINATES else 1.0
            continue
        leg, joint_type = name.split("_", 1)
        other = ("left" if leg == "right" else "right") + "_" + joint_type
        matrix[row, coordinates.index(other)] = -1.0 if joint_type in MIRRORED_JOINT_TYPES else 1.0
    return matrix


def sole_geometry(parameters: dict) -> dict:
    """The sole rectangle (length, width, thickness) and its centre in the foot's frame."""
    sole = parameters["geometry"]["sole"]
    # the right foot's centre (a point foot's contact may sit to the side of its last joint; the left is its mirror)
    centre = (float(sole["centre_forward"]), float(sole.get("centre_lateral", 0.0)),
              -float(parameters["geometry"]["ankle_height"]))
    return {"length": float(sole["length"]), "width": float(sole["width"]),
            "thickness": float(sole["thickness"]), "centre": centre}


def base_chain() -> tuple[list[Body], str]:
    """world -> x -> y -> z -> roll -> pitch: the massless links below the base body (its joint is yaw), and
    the last one's name."""
    zero = (0.0, 0.0, 0.0)
    bodies = [Body("world", None, None, "root", AXES["x"], zero, 0.0, zero, NO_INERTIA)]
    chain = [("x", "prismatic", "x"), ("y", "prismatic", "y"), ("z", "prismatic", "z"),
             ("roll", "revolute", "x"), ("pitch", "revolute", "y")]
    parent = "world"
    for joint, kind, axis in chain:
        link = f"base_{joint}_link"
        bodies.append(Body(link, parent, joint, kind, AXES[axis], zero, 0.0, zero, NO_INERTIA))
        parent = link
    return bodies, parent


def sole_bodies(leg: str, foot: str, sole: dict) -> list[Body]:
    """The contact frames of a sole (its centre and corners) as frames of the foot body."""
    x, y, z = sole["centre"]
    lateral = (-y if leg == "left" else y) + 0.0            # the right foot's centre, mirrored (+ 0.0: no -0.0)
    side = {**sole, "centre": (x, lateral, z)}
    return [Body(sole_frame_name(leg, point), foot, None, "fixed", AXES["x"], sole_point(side, point), 0.0,
                 (0.0, 0.0, 0.0), NO_INERTIA) for point in SOLE_POINTS]


def sole_point(sole: dict, point: str) -> tuple[float, float, float]:
    x, y, z = sole["centre"]
    if point == "centre":
        return (x, y, z)
    front_back, left_right = point.split("_")
    x += (0.5 if front_back == "front" else -0.5) * sole["length"]
    y += (0.5 if left_right == "left" else -0.5) * sole["width"]
    return (x, y, z)


def standing_posture(model: FlatFootModel, *, hip_abduction: float = 0.04) -> np.ndarray:
    """The yaml's sagittal posture plus a symmetric hip abduction, the lowest sole corner at z = 0.

    The ankle's frontal joint undoes the abduction; with the hip flexed the sole normal is then
    vertical to within 1e-4 rad (corners within 0.1 mm of the floor) and the foot toes in by
    2.5e-3 rad, which the sole contact absorbs.
    """
    q = model.standing_configuration()
    index = {name: i for i, name in enumerate(model.coordinates)}
    # right leg: abduction is negative about +x (see atalante.yaml); left leg: positive.
    for leg, sign in (("right", -1.0), ("left", 1.0)):
        q[index[f"{leg}_hip_frontal"]] = sign * hip_abduction
        if f"{leg}_ankle_frontal" in index:         # a point foot has no ankle
            q[index[f"{leg}_ankle_frontal"]] = -sign * hip_abduction      # keeps the sole parallel to the floor
    return model.place_on_ground(q)


def read_only(array: np.ndarray) -> np.ndarray:
    array = np.array(array, dtype=float)
    array.setflags(write=False)
    return array


# ====================================================================== URDF
def _urdf(model: FlatFootModel) -> str:
    lines = ['<?xml version="1.0"?>', f'<robot name="{model.name}">', *urdf_visuals.materials()]
    visuals = _urdf_visuals(model)
    for body in model.bodies:
        lines.append(f'  <link name="{body.name}">{_urdf_inertial(body)}{visuals.get(body.name, "")}</link>')
        if body.parent is None:
            continue
        joint_name = body.joint if body.joint else f"{body.name}_fixed"
        lines.append(f'  <joint name="{joint_name}" type="{body.joint_type}">')
        lines.append(f'    <parent link="{body.parent}"/><child link="{body.name}"/>')
        lines.append(f'    <origin xyz="{_vector(body.joint_origin)}" rpy="0 0 0"/>')
        if body.joint_type != "fixed":
            lines.append(f'    <axis xyz="{_vector(body.axis)}"/>')
            lines.append(_urdf_limit(model, body))
        lines.append("  </joint>")
    lines.append("</robot>")
    return "\n".join(lines) + "\n"


# Visual sizes (RViz / Foxglove only). ASSUMPTION: tube radii, pelvis depth and height; the lengths, hip
# width and sole come from atalante.yaml (adjusted to the wearer), the wearer's trunk from Winter's tables.
TUBE_RADIUS = 0.035
WEARER_RADIUS = {"thigh": 0.07, "shank": 0.05}
PELVIS_DEPTH, PELVIS_HEIGHT = 0.12, 0.15


def _urdf_visuals(model: FlatFootModel) -> dict[str, str]:
    """Per link: a tube from its origin to each child joint (thighs, shanks, the pelvis to the hips), the
    pelvis as a box, each sole as a plate, and the wearer's trunk, thighs and shanks inside."""
    visuals: dict[str, str] = {}

    def add(link: str, xml: str) -> None:
        visuals[link] = visuals.get(link, "") + xml

    geometry = model.parameters["geometry"]
    add("pelvis", urdf_visuals.box((0, 0, 0), (PELVIS_DEPTH, 2 * geometry["hip_half_width"], PELVIS_HEIGHT)))
    for body in model.bodies:
        if body.parent in (None, "world") or body.joint_type == "fixed" or body.parent == "pelvis":
            continue
        add(body.parent, urdf_visuals.cylinder_between((0, 0, 0), body.joint_origin, TUBE_RADIUS))
    sole = sole_geometry(model.parameters)
    for leg in model.parameters["legs"]:
        add(f"{leg}_foot", urdf_visuals.box(sole["centre"], (sole["length"], sole["width"], sole["thickness"]),
                                            "joint"))
    for segment in human.segments(model.subject).values():
        if segment.name == "hat":         # head, arms and trunk above the hip
            add("pelvis", urdf_visuals.cylinder_between((0, 0, 0), (0, 0, segment.length), 0.12, "wearer"))
        elif segment.name in WEARER_RADIUS:
            for leg in model.parameters["legs"]:
                add(f"{leg}_{segment.name}", urdf_visuals.cylinder_between(
                    (0, 0, 0), (0, 0, -segment.length), WEARER_RADIUS[segment.name], "wearer"))
    return visuals


def _urdf_inertial(body: Body) -> str:
    if body.mass <= 0:
        return ""
    (ixx, ixy, ixz), (_, iyy, iyz), (_, _, izz) = body.inertia
    return (f'<inertial><origin xyz="{_vector(body.com)}" rpy="0 0 0"/><mass value="{body.mass!r}"/>'
            f'<inertia ixx="{ixx!r}" ixy="{ixy!r}" ixz="{ixz!r}" iyy="{iyy!r}" iyz="{iyz!r}" izz="{izz!r}"/>'
            f'</inertial>')


def _urdf_limit(model: FlatFootModel, body: Body) -> str:
    if body.limits is None:     # floating-base joints: unlimited
        return '    <limit lower="-1e3" upper="1e3" effort="0" velocity="1e3"/>'
    actuator = next(actuator for actuator in model.actuators if actuator.joint == body.joint)
    low, high = body.limits
    return (f'    <limit lower="{low!r}" upper="{high!r}" effort="{actuator.torque!r}" '
            f'velocity="{actuator.velocity!r}"/>')


def _vector(values) -> str:
    return " ".join(repr(float(value)) for value in values)
