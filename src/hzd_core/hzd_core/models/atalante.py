"""The Atalante-like exoskeleton (optionally with a human inside) as an immutable model.

``build_model(subject)`` reads every number from ``atalante.yaml`` (conventions documented
there), attaches the human subject's segments (``hzd_core.human``) rigidly to the
exoskeleton's, and returns an :class:`FlatFootModel`: the rigid bodies as one neutral
kinematic tree, from which both the URDF (Pinocchio) and the MJCF (MuJoCo,
``hzd_core.sim.flat_foot_mujoco``) are written, so the two simulators see the same numbers.

Floating base: six joints in a chain (prismatic x, y, z, then revolute roll, pitch, yaw,
intrinsic X-Y'-Z''), so nq = nv = 18 and q, dq are the same vectors in Pinocchio and MuJoCo.
"""

from __future__ import annotations

import copy
import functools
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType

import numpy as np
import yaml

from hzd_core import human
from hzd_core.models import MODEL_FILES, urdf_visuals

MODEL_FILE = MODEL_FILES["atalante"]
URDF_FILE = Path(__file__).with_name("atalante.urdf")      # the empty exoskeleton: build_model().urdf
BASE_COORDINATES = ("x", "y", "z", "roll", "pitch", "yaw")
LATERAL_BASE_COORDINATES = ("y", "roll", "yaw")
MIRRORED_JOINT_TYPES = ("hip_frontal", "hip_transverse", "ankle_frontal")
SOLE_POINTS = ("centre", "front_left", "front_right", "back_left", "back_right")
AXES = {"x": (1.0, 0.0, 0.0), "y": (0.0, 1.0, 0.0), "z": (0.0, 0.0, 1.0)}
NO_INERTIA = ((0.0,) * 3,) * 3
JOINT_AXES = {"hip_sagittal": "y", "hip_frontal": "x", "hip_transverse": "z",
              "knee": "y", "ankle_sagittal": "y", "ankle_frontal": "x"}
# The exoskeleton segment that each joint moves (its child body).
JOINT_CHILD = {"hip_sagittal": "hip_sagittal_link", "hip_frontal": "hip_frontal_link", "hip_transverse": "thigh",
               "knee": "shank", "ankle_sagittal": "ankle_link", "ankle_frontal": "foot"}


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
    model_file: str = str(MODEL_FILE)           # the parameter file the model was built from (gaits name it)

    # ---------------------------------------------------------------- sizes
    @property
    def name(self) -> str:
        """The robot's name (the registry's, which its gaits carry)."""
        return str(self.parameters.get("name", "atalante"))

    @property
    def nq(self) -> int:
        return len(self.coordinates)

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
        model.name = "atalante"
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


# ====================================================================== building
def load_parameters(path: str | Path = MODEL_FILE) -> dict:
    with open(path) as handle:
        return yaml.safe_load(handle)


def build_model(subject: human.HumanSubject | None = None, *, parameters: dict | None = None) -> FlatFootModel:
    """The exoskeleton with ``subject`` strapped in (None: the empty exoskeleton)."""
    # A private copy: later changes to the caller's dict cannot reach the built model.
    parameters = load_parameters() if parameters is None else copy.deepcopy(parameters)
    lengths = _segment_lengths(parameters, subject)
    human_parts = human.segments(subject)
    bodies = _base_bodies(parameters, human_parts) + [
        body for leg in parameters["legs"] for body in _leg_bodies(parameters, leg, lengths, human_parts)
    ]
    coordinates = tuple(parameters["coordinates"])
    joint_names = tuple(body.joint for body in bodies if body.joint_type in ("prismatic", "revolute"))
    if joint_names != coordinates:
        raise ValueError(f"the tree's joints {joint_names} do not follow the yaml coordinates {coordinates}")
    sole = sole_geometry(parameters)
    return FlatFootModel(
        parameters=MappingProxyType(parameters),
        subject=subject,
        coordinates=coordinates,
        actuated=coordinates[len(BASE_COORDINATES):],
        bodies=tuple(bodies),
        actuators=tuple(_actuators(parameters)),
        relabel=read_only(relabel_matrix(coordinates)),
        contact_frames=contact_frame_map(parameters["legs"]),
        sole=MappingProxyType(sole),
        segment_lengths=MappingProxyType(lengths),
        human_segments=MappingProxyType(human_parts),
    )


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


def _segment_lengths(parameters: dict, subject: human.HumanSubject | None) -> dict:
    """Exoskeleton thigh/shank tubes: the defaults, or adjusted to the subject's lengths."""
    geometry = parameters["geometry"]
    lengths = {"thigh": geometry["thigh_length"], "shank": geometry["shank_length"],
               "ankle_height": geometry["ankle_height"]}
    if subject is None:
        return lengths
    for segment in ("thigh", "shank"):
        value = getattr(subject, f"{segment}_length")
        low, high = geometry[f"{segment}_length_range"]
        if not low <= value <= high:
            raise ValueError(f"the subject's {segment} length {value:.3f} m is outside the exoskeleton's "
                             f"adjustment range {low}..{high} m")
        lengths[segment] = float(value)
    return lengths


def sole_geometry(parameters: dict) -> dict:
    """The sole rectangle (length, width, thickness) and its centre in the foot's frame."""
    sole = parameters["geometry"]["sole"]
    centre = (float(sole["centre_forward"]), 0.0, -float(parameters["geometry"]["ankle_height"]))
    return {"length": float(sole["length"]), "width": float(sole["width"]),
            "thickness": float(sole["thickness"]), "centre": centre}


def _actuators(parameters: dict):
    for leg in parameters["legs"]:
        for joint_type in parameters["joint_types"]:
            spec = parameters["joints"][joint_type]
            yield Actuator(
                joint=f"{leg}_{joint_type}",
                position=_mirrored_range(spec["range"], leg, joint_type),
                velocity=float(spec["velocity"]), torque=float(spec["torque"]),
                gear_ratio=float(spec["gear_ratio"]), torque_constant=float(spec["torque_constant"]),
                max_current=float(spec["max_current"]), rotor_inertia=float(spec["rotor_inertia"]),
            )


def _mirrored_range(right_range, leg: str, joint_type: str) -> tuple[float, float]:
    low, high = (float(value) for value in right_range)
    if leg == "left" and joint_type in MIRRORED_JOINT_TYPES:
        return (-high, -low)
    return (low, high)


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
    return [Body(sole_frame_name(leg, point), foot, None, "fixed", AXES["x"], sole_point(sole, point), 0.0,
                 (0.0, 0.0, 0.0), NO_INERTIA) for point in SOLE_POINTS]


def _base_bodies(parameters: dict, human_parts: dict) -> list[Body]:
    """world -> x -> y -> z -> roll -> pitch -> pelvis (yaw joint). Intermediate links are massless."""
    bodies, parent = base_chain()
    mass, com, inertia = _combine(_exo_segment(parameters, "pelvis", "left", None), _human_part(human_parts, "pelvis"))
    bodies.append(Body("pelvis", parent, "yaw", "revolute", AXES["z"], (0.0, 0.0, 0.0), mass, com, inertia))
    return bodies


def _leg_bodies(parameters: dict, leg: str, lengths: dict, human_parts: dict) -> list[Body]:
    side = -1.0 if leg == "right" else 1.0
    origins = {
        "hip_sagittal": (0.0, side * parameters["geometry"]["hip_half_width"], 0.0),
        "hip_frontal": (0.0, 0.0, 0.0),
        "hip_transverse": (0.0, 0.0, 0.0),
        "knee": (0.0, 0.0, -lengths["thigh"]),
        "ankle_sagittal": (0.0, 0.0, -lengths["shank"]),
        "ankle_frontal": (0.0, 0.0, 0.0),
    }
    bodies = []
    parent = "pelvis"
    for joint_type in parameters["joint_types"]:
        segment = JOINT_CHILD[joint_type]
        exo = _exo_segment(parameters, segment, leg, lengths.get(segment))
        mass, com, inertia = _combine(exo, _human_part(human_parts, segment))
        actuator_range = _mirrored_range(parameters["joints"][joint_type]["range"], leg, joint_type)
        name = f"{leg}_{segment}"
        bodies.append(Body(name, parent, f"{leg}_{joint_type}", "revolute", AXES[JOINT_AXES[joint_type]],
                           origins[joint_type], mass, com, inertia, limits=actuator_range))
        parent = name
    return bodies + sole_bodies(leg, parent, sole_geometry(parameters))


def sole_point(sole: dict, point: str) -> tuple[float, float, float]:
    x, y, z = sole["centre"]
    if point == "centre":
        return (x, y, z)
    front_back, left_right = point.split("_")
    x += (0.5 if front_back == "front" else -0.5) * sole["length"]
    y += (0.5 if left_right == "left" else -0.5) * sole["width"]
    return (x, y, z)


def _exo_segment(parameters: dict, segment: str, leg: str, length: float | None):
    """(mass, com, inertia) of an exoskeleton segment in its body frame, mirrored for the right leg."""
    spec = parameters["segments"][segment]
    outward = -1.0 if leg == "right" else 1.0
    com = np.array([spec["com"]["forward"], outward * spec["com"]["outward"], spec["com"]["up"]], dtype=float)
    if "com_fraction" in spec:
        com[2] -= spec["com_fraction"] * length
    return float(spec["mass"]), com, np.diag(np.asarray(spec["inertia"], dtype=float))


def _human_part(human_parts: dict, segment: str):
    for part in human_parts.values():
        if part.attached_to == segment:
            return part.mass, part.com, part.inertia
    return None


def _combine(first, second):
    """Two rigid bodies in one frame -> mass, COM, inertia about the combined COM (parallel axes)."""
    parts = [part for part in (first, second) if part is not None]
    mass = sum(part[0] for part in parts)
    com = sum(part[0] * np.asarray(part[1]) for part in parts) / mass
    inertia = np.zeros((3, 3))
    for part_mass, part_com, part_inertia in parts:
        offset = np.asarray(part_com) - com
        inertia += part_inertia + part_mass * (offset @ offset * np.eye(3) - np.outer(offset, offset))
    return float(mass), tuple(float(value) for value in com), tuple(tuple(float(v) for v in row) for row in inertia)


def read_only(array: np.ndarray) -> np.ndarray:
    array = np.array(array, dtype=float)
    array.setflags(write=False)
    return array


# ====================================================================== URDF
def _urdf(model: FlatFootModel) -> str:
    lines = ['<?xml version="1.0"?>', '<robot name="atalante">', *urdf_visuals.materials()]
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
