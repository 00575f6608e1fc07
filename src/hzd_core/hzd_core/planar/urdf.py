"""A planar point-foot biped's links from its URDF, read with Pinocchio: the chain is checked, then measured.

The planar model (:class:`hzd_core.planar.model.PlanarBipedModel`) is a torso and two identical legs of a
thigh and a shin, every joint about the plane's normal, both hips on one axis, every link's COM on the line
between its joints, the foot a point on the shin's line. :func:`read_planar_urdf` checks that the URDF is
such a chain and derives the model's numbers from it:

* masses: Pinocchio's body masses (a link fixed to another is lumped into it, as Pinocchio does);
* lengths: hip to knee and knee to foot frame, from the joint origins and the foot frame's placement;
* COM offsets: the body COM's distance along the link from the joint above it;
* inertias: the body inertia about its COM, around the plane normal.

What the model cannot represent is refused with one line naming it: a COM off its link's line, legs that
differ, hips apart, a leg that does not hang straight down at the URDF's zero angles, a joint about another
axis, mass outside the torso's subtree. Products of inertia and out-of-plane COM offsets are accepted: they
do not enter planar motion. :func:`dynamics_difference` measures the result: the CasADi model's mass matrix
and bias against Pinocchio's on the URDF itself (the base link's subtree on a planar root joint).
"""

from __future__ import annotations

import xml.etree.ElementTree as ElementTree
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

GEOMETRY_TOLERANCE = 1e-6       # m: how far a joint, foot or COM may sit from where the planar model puts it
INERTIAL_TOLERANCE = 1e-6       # relative: how much the two legs' masses and inertias may differ
AXIS_TOLERANCE = 1e-9           # |axis x normal| of a joint "about the normal"
AXES = {"+x": (1, 0, 0), "-x": (-1, 0, 0), "+y": (0, 1, 0), "-y": (0, -1, 0), "+z": (0, 0, 1), "-z": (0, 0, -1)}


class UrdfError(ValueError):
    """A URDF that is not a planar point-foot biped the model represents; the message says why."""


@dataclass(frozen=True)
class Leg:
    """One leg's URDF names: its hip and knee joints and the frame of its point foot."""

    hip: str
    knee: str
    foot: str


@dataclass(frozen=True)
class PlaneFrame:
    """The plane of motion in the base link's frame: forward, up, and the normal every joint turns about
    (normal = up x forward, so that a positive angle carries up toward forward, the model's convention)."""

    forward: np.ndarray
    up: np.ndarray

    @classmethod
    def from_names(cls, forward: str, up: str) -> PlaneFrame:
        for value in (forward, up):
            if value not in AXES:
                raise UrdfError(f"frame axis {value!r} is not one of {sorted(AXES)}")
        frame = cls(np.array(AXES[forward], dtype=float), np.array(AXES[up], dtype=float))
        if abs(frame.forward @ frame.up) > 0:
            raise UrdfError(f"frame: forward {forward} and up {up} must be perpendicular axes of the base link")
        return frame

    @property
    def normal(self) -> np.ndarray:
        return np.cross(self.up, self.forward)

    def planar(self, vector) -> np.ndarray:
        """(forward, up) coordinates of a vector of the base frame."""
        return np.array([self.forward @ vector, self.up @ vector])


@dataclass(frozen=True)
class PlanarUrdf:
    """The URDF read as a planar biped: the derived link numbers and what maps the model onto Pinocchio."""

    links: dict                     # torso / thigh / shin: mass, lengths, COM offsets, inertia_yy (the schema's)
    hip: np.ndarray                 # the hip in the base frame, (forward, up) (the model's x, z are the hip's)
    signs: dict                     # URDF joint -> +1 or -1: its angle is sign * the model's angle
    limits: dict                    # URDF joint -> {lower, upper, effort, velocity} in the URDF's own sign
    pinocchio: pin.Model            # the base link's subtree on a planar root joint (forward, up, pitch)


def read_planar_urdf(text: str, base_link: str, legs: dict[str, Leg], frame: PlaneFrame,
                     gravity: float = 9.81) -> PlanarUrdf:
    """Check and measure the URDF ``text`` as a planar biped of the two ``legs`` (by label; the links' numbers
    are the first leg's, which must equal the second's)."""
    subtree = _subtree_xml(text, base_link)
    full = _build(text)
    model = _build(subtree, _planar_root(frame))
    model.gravity = pin.Motion(-gravity * frame.up, np.zeros(3))
    _check_mass_outside(full, model, base_link)
    joints = _check_topology(model, legs)
    data = model.createData()
    q0 = pin.neutral(model)
    pin.framesForwardKinematics(model, data, q0)
    pin.computeJointJacobians(model, data, q0)
    signs = {name: _axis_sign(model, data, joint, name, frame) for name, joint in joints.items()}
    points = {side: _leg_points(model, data, leg, frame) for side, leg in legs.items()}
    hip = _common_hip(points, legs)
    legs_measured = {side: _leg_links(model, data, leg, points[side], frame) for side, leg in legs.items()}
    _check_same_legs(legs_measured, legs)
    torso = _body(model, data, 1, hip, frame, base_link)
    links = {"torso": {"mass": torso["mass"], "com_above_hip": torso["along"], "inertia_yy": torso["inertia_yy"]},
             **legs_measured[next(iter(legs))]}
    limits = {name: _joint_limits(model, joint) for name, joint in joints.items()}
    return PlanarUrdf(links=links, hip=hip, signs=signs, limits=limits, pinocchio=model)


# ---------------------------------------------------------------------- parsing
def _subtree_xml(text: str, base_link: str) -> str:
    """The URDF with only ``base_link`` and what hangs from it (a boom or planar carrier above it is cut)."""
    try:
        robot = ElementTree.fromstring(text)
    except ElementTree.ParseError as error:
        raise UrdfError(f"the URDF does not parse as XML: {error}") from None
    if robot.tag != "robot":
        raise UrdfError(f"the URDF's root element is <{robot.tag}>, not <robot>")
    links = {link.get("name") for link in robot.findall("link")}
    if base_link not in links:
        raise UrdfError(f"base link {base_link!r} is not a link of the URDF (links: {sorted(links)})")
    kept, children = {base_link}, _children(robot)
    frontier = [base_link]
    while frontier:                  # each link once: a URDF with a loop of joints must not hang the reader
        below = [link for link in children.get(frontier.pop(), []) if link not in kept]
        kept.update(below)
        frontier += below
    for element in list(robot):
        if element.tag == "link" and element.get("name") not in kept:
            robot.remove(element)
        elif element.tag == "joint" and _child_link(element) not in kept - {base_link}:
            robot.remove(element)
    return ElementTree.tostring(robot, encoding="unicode")


def _children(robot) -> dict[str, list[str]]:
    children = {}
    for joint in robot.findall("joint"):
        parent = joint.find("parent")
        if parent is not None and _child_link(joint) is not None:
            children.setdefault(parent.get("link"), []).append(_child_link(joint))
    return children


def _child_link(joint):
    child = joint.find("child")
    return None if child is None else child.get("link")


def _build(text: str, root_joint=None) -> pin.Model:
    try:
        return pin.buildModelFromXML(text) if root_joint is None else pin.buildModelFromXML(text, root_joint)
    except Exception as error:       # Pinocchio's parser raises whatever its C++ throws; name it in one line
        message = str(error).strip().splitlines()[0] if str(error).strip() else type(error).__name__
        raise UrdfError(f"Pinocchio cannot build a model from the URDF: {message}") from None


def _planar_root(frame: PlaneFrame):
    """The planar base: slide forward, slide up, turn about the normal (the model's x, z, pitch)."""
    root = pin.JointModelComposite()
    root.addJoint(pin.JointModelPrismaticUnaligned(frame.forward))
    root.addJoint(pin.JointModelPrismaticUnaligned(frame.up))
    root.addJoint(pin.JointModelRevoluteUnaligned(frame.normal))
    return root


# ---------------------------------------------------------------------- checks
def _check_mass_outside(full: pin.Model, subtree: pin.Model, base_link: str) -> None:
    outside = sum(i.mass for i in full.inertias) - sum(i.mass for i in subtree.inertias)
    if abs(outside) > INERTIAL_TOLERANCE * max(1.0, sum(i.mass for i in full.inertias)):
        raise UrdfError(f"{outside:.4g} kg of the URDF's links lie outside {base_link!r} and what hangs from it "
                        "(a boom or carrier above the base must be massless: the planar model has no such body)")


def _check_topology(model: pin.Model, legs: dict[str, Leg]) -> dict[str, int]:
    """URDF joint name -> Pinocchio joint id of the four leg joints: a chain base -> hip -> knee -> foot."""
    below_base = list(model.names)[2:]          # universe and the planar root come first
    joints = {}
    for side, leg in legs.items():
        for name in (leg.hip, leg.knee):
            if name not in below_base:
                raise UrdfError(f"{side} leg: joint {name!r} is not a moving joint below the base link "
                                f"(moving joints there: {below_base})")
            joints[name] = model.getJointId(name)
        _expect_parent(model, joints[leg.hip], 1, f"{side} hip {leg.hip!r}", "the base link")
        _expect_parent(model, joints[leg.knee], joints[leg.hip], f"{side} knee {leg.knee!r}", f"hip {leg.hip!r}")
        _check_foot(model, leg, joints[leg.knee], side)
    extra = sorted(set(below_base) - set(joints))
    if extra:
        raise UrdfError(f"moving joints {extra} are not a leg's hip or knee: the planar model has four leg joints "
                        "only (fix them in the URDF)")
    for name, joint in joints.items():
        if model.joints[joint].nv != 1:
            raise UrdfError(f"joint {name!r} ({model.joints[joint].shortname()}) has {model.joints[joint].nv} "
                            "degrees of freedom; a leg joint must be revolute")
    return joints


def _expect_parent(model: pin.Model, joint: int, parent: int, what: str, expected: str) -> None:
    if model.parents[joint] != parent:
        raise UrdfError(f"{what} hangs from {model.names[model.parents[joint]]!r}, not from {expected}: the planar "
                        "model is a chain base -> hip -> knee -> foot per leg")


def _check_foot(model: pin.Model, leg: Leg, knee: int, side: str) -> None:
    if not model.existFrame(leg.foot):
        raise UrdfError(f"{side} leg: foot frame {leg.foot!r} is not a link or joint of the URDF")
    parent = model.frames[model.getFrameId(leg.foot)].parentJoint
    if parent != knee:
        raise UrdfError(f"{side} foot frame {leg.foot!r} moves with joint {model.names[parent]!r}, not with knee "
                        f"{leg.knee!r}: the foot must be fixed to the shin")


def _axis_sign(model: pin.Model, data: pin.Data, joint: int, name: str, frame: PlaneFrame) -> int:
    """+1 when the joint turns about the plane normal, -1 about its opposite; anything else is refused."""
    jacobian = pin.getJointJacobian(model, data, joint, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
    column = jacobian[:, model.joints[joint].idx_v]
    linear, angular = column[:3], column[3:]
    if np.linalg.norm(linear) > AXIS_TOLERANCE or abs(np.linalg.norm(angular) - 1.0) > AXIS_TOLERANCE:
        raise UrdfError(f"joint {name!r} ({model.joints[joint].shortname()}) is not revolute; a leg joint must be")
    if np.linalg.norm(np.cross(angular, frame.normal)) > AXIS_TOLERANCE:
        raise UrdfError(f"joint {name!r} turns about {np.round(angular, 6).tolist()} in the base frame, not about the "
                        f"plane normal {frame.normal.tolist()}: every leg joint must turn about one axis")
    return 1 if angular @ frame.normal > 0 else -1


def _check_same_legs(measured: dict, legs: dict[str, Leg]) -> None:
    first, second = legs
    for link, numbers in measured[first].items():
        for key, value in numbers.items():
            other = measured[second][link][key]
            if abs(value - other) > INERTIAL_TOLERANCE * max(abs(value), abs(other), 1.0):
                raise UrdfError(f"the legs differ: {link} {key} {value:.6g} ({first} leg) against {other:.6g} "
                                f"({second} leg); the planar model has one thigh and one shin for both legs")


# ---------------------------------------------------------------------- measuring
def _common_hip(points: dict, legs: dict[str, Leg]) -> np.ndarray:
    first, second = legs
    hip, apart = points[first]["hip"], float(np.linalg.norm(points[second]["hip"] - points[first]["hip"]))
    if apart > GEOMETRY_TOLERANCE:
        raise UrdfError(f"the hips ({legs[first].hip}, {legs[second].hip}) lie {apart:.4g} m apart in the plane; the "
                        "planar model puts both hips on one axis")
    return hip


def _origin(data: pin.Data, joint: int, frame: PlaneFrame) -> np.ndarray:
    return frame.planar(data.oMi[joint].translation)


def _leg_points(model: pin.Model, data: pin.Data, leg: Leg, frame: PlaneFrame) -> dict:
    hip, knee = _origin(data, model.getJointId(leg.hip), frame), _origin(data, model.getJointId(leg.knee), frame)
    foot = frame.planar(data.oMf[model.getFrameId(leg.foot)].translation)
    return {"hip": hip, "knee": knee, "foot": foot}


def _segment_length(top: np.ndarray, bottom: np.ndarray, what: str) -> float:
    """Length of a link that hangs straight down from ``top`` to ``bottom`` at the URDF's zero angles."""
    forward, down = bottom[0] - top[0], top[1] - bottom[1]
    if abs(forward) > GEOMETRY_TOLERANCE or down <= GEOMETRY_TOLERANCE:
        raise UrdfError(f"{what} is {forward:+.4g} m forward and {-down:+.4g} m up of the joint above it at the "
                        "URDF's zero angles; the planar model's zero posture hangs every leg straight down")
    return float(down)


def _leg_links(model: pin.Model, data: pin.Data, leg: Leg, points: dict, frame: PlaneFrame) -> dict:
    thigh_length = _segment_length(points["hip"], points["knee"], f"knee {leg.knee!r}")
    shin_length = _segment_length(points["knee"], points["foot"], f"foot {leg.foot!r}")
    thigh = _body(model, data, model.getJointId(leg.hip), points["hip"], frame, f"thigh (below {leg.hip!r})")
    shin = _body(model, data, model.getJointId(leg.knee), points["knee"], frame, f"shin (below {leg.knee!r})")
    return {"thigh": {"mass": thigh["mass"], "length": thigh_length, "com_below_hip": -thigh["along"],
                      "inertia_yy": thigh["inertia_yy"]},
            "shin": {"mass": shin["mass"], "length": shin_length, "com_below_knee": -shin["along"],
                     "inertia_yy": shin["inertia_yy"]}}


def _body(model: pin.Model, data: pin.Data, joint: int, origin: np.ndarray, frame: PlaneFrame, what: str) -> dict:
    """Mass, COM offset up from ``origin`` along the link's line, and inertia about the normal of one body."""
    inertia = model.inertias[joint]
    if inertia.mass <= 0:
        raise UrdfError(f"the {what} has no mass in the URDF; every link of the planar model needs one")
    placement = data.oMi[joint]
    com = frame.planar(placement.act(inertia.lever)) - origin
    if abs(com[0]) > GEOMETRY_TOLERANCE:
        raise UrdfError(f"the COM of the {what} lies {com[0]:+.4g} m forward of its link's line at the URDF's zero "
                        "angles; the planar model puts every COM on its link's line")
    rotation = placement.rotation
    inertia_yy = frame.normal @ rotation @ inertia.inertia @ rotation.T @ frame.normal
    return {"mass": float(inertia.mass), "along": float(com[1]), "inertia_yy": float(inertia_yy)}


def _joint_limits(model: pin.Model, joint: int) -> dict:
    j = model.joints[joint]
    lower, upper = model.lowerPositionLimit[j.idx_q], model.upperPositionLimit[j.idx_q]
    bounded = j.nq == 1 and np.isfinite(lower) and np.isfinite(upper) and lower < upper
    return {"lower": float(lower) if bounded else None, "upper": float(upper) if bounded else None,
            "effort": float(model.effortLimit[j.idx_v]), "velocity": float(model.velocityLimit[j.idx_v])}


# ---------------------------------------------------------------------- the measurement of the derivation
def dynamics_difference(urdf: PlanarUrdf, model, coordinates_to_joints: dict[str, str], states) -> dict:
    """Largest |M - M_pin| and |h - h_pin| over ``states`` ((q, dq) pairs in the model's coordinates): the
    model's CasADi dynamics against Pinocchio's on the URDF (``coordinates_to_joints``: model coordinate ->
    URDF joint; the base coordinates map through the hip's offset in the base frame)."""
    pin_model = urdf.pinocchio.copy()
    armature = np.zeros(pin_model.nv)
    joints = {name: pin_model.joints[pin_model.getJointId(joint)] for name, joint in coordinates_to_joints.items()}
    for name, joint in joints.items():
        armature[joint.idx_v] = model.armature[model.coordinates.index(name)]
    pin_model.armature = armature
    data = pin_model.createData()
    worst = {"mass_matrix": 0.0, "bias": 0.0, "scale": 0.0}
    for q, dq in states:
        config, jacobian, drift = _to_pinocchio(urdf, model, joints, coordinates_to_joints, q, dq)
        velocity = jacobian @ dq
        crba = pin.crba(pin_model, data, config)
        crba = np.triu(crba) + np.triu(crba, 1).T
        mass_matrix = jacobian.T @ crba @ jacobian
        bias = jacobian.T @ (pin.nonLinearEffects(pin_model, data, config, velocity) + crba @ drift)
        ours_m, ours_h = np.array(model.mass_matrix(q)), np.array(model.bias(q, dq)).ravel()
        worst["mass_matrix"] = max(worst["mass_matrix"], float(np.max(np.abs(ours_m - mass_matrix))))
        worst["bias"] = max(worst["bias"], float(np.max(np.abs(ours_h - bias))))
        worst["scale"] = max(worst["scale"], float(np.max(np.abs(mass_matrix))), float(np.max(np.abs(bias))))
    return worst


def _to_pinocchio(urdf: PlanarUrdf, model, joints: dict, coordinates_to_joints: dict, q, dq):
    """Pinocchio's configuration of the model's state, the velocity map J (v_pin = J dq) and its drift dJ/dt dq.

    The root joint places the base origin; the model's x, z are the hip's: base = hip - R(pitch) hip_offset.
    """
    index = {name: i for i, name in enumerate(model.coordinates)}
    pitch, rate = q[index["pitch"]], dq[index["pitch"]]
    c, s = np.cos(pitch), np.sin(pitch)
    hf, hu = urdf.hip
    config = pin.neutral(urdf.pinocchio)
    config[:3] = [q[index["x"]] - (c * hf + s * hu), q[index["z"]] - (-s * hf + c * hu), pitch]
    jacobian = np.zeros((urdf.pinocchio.nv, model.n))
    base = [index["x"], index["z"], index["pitch"]]
    jacobian[:3, base] = [[1, 0, s * hf - c * hu], [0, 1, c * hf + s * hu], [0, 0, 1]]
    drift = np.zeros(urdf.pinocchio.nv)
    drift[:2] = np.array([c * hf + s * hu, -s * hf + c * hu]) * rate ** 2
    for name, joint in joints.items():
        sign, angle = urdf.signs[coordinates_to_joints[name]], q[index[name]]
        config[joint.idx_q:joint.idx_q + joint.nq] = [sign * angle] if joint.nq == 1 else [np.cos(sign * angle),
                                                                                            np.sin(sign * angle)]
        jacobian[joint.idx_v, index[name]] = sign
    return config, jacobian, drift
