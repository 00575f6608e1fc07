"""A floating-base biped on flat feet from its own URDF, read with Pinocchio: the legs are checked, then measured.

The 3D flat-foot model (:class:`hzd_core.atalante.model.FlatFootModel`: the body tree the gait NLP, the
MuJoCo simulation and the controller read) is a base body on six single-DoF joints and two legs of six
revolute joints each -- a hip's sagittal, frontal and transverse joints, a knee, an ankle's sagittal and
frontal joints, in any order along the leg -- ending in a flat sole. :func:`read_flat_foot_urdf` takes a URDF
whose root link is the base (a humanoid's pelvis), locks every joint outside the legs at its posture
(``pinocchio.buildReducedModel``: an upper body becomes part of the base body), and derives the tree:

* each body's mass, COM and inertia about it: Pinocchio's, in the frame of the joint that moves it;
* each joint's origin in its parent's frame: Pinocchio's joint placement, which must be a translation
  (every frame parallel to the base's at zero angles, as the model's kinematics assume);
* each joint's axis: +x, +y or +z of its frame, the one its role turns about (sagittal joints and the knee
  about +y, frontal about +x, transverse about +z: the conventions of the packaged exoskeleton's model);
* the sole: the robot file's sole frame on the last joint, and the rectangle given around it.

The model's coordinates are named by role (``right_hip_sagittal``...); the robot file's ``joints`` map them
to the URDF's joints. What the model cannot represent is refused with one line naming it. The legs must be
mirror images of each other (the gait's relabelling swaps them every step): :func:`mirror_asymmetry` is
measured and a URDF whose legs differ more than MIRROR_TOLERANCE is refused.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from hzd_core.flat_foot.model import BASE_COORDINATES, JOINT_AXES, MIRRORED_JOINT_TYPES

JOINT_TYPES = tuple(JOINT_AXES)
LEGS = ("right", "left")
HIP_JOINTS = ("hip_sagittal", "hip_frontal", "hip_transverse")
ANKLE_JOINTS = ("ankle_sagittal", "ankle_frontal")
POINT_FOOT_JOINTS = ("hip_sagittal", "knee")
MIRRORED = np.diag([1.0, -1.0, 1.0])           # y -> -y
PLACEMENT_TOLERANCE = 1e-9                     # |R - I| of a joint or sole placement "parallel to its parent"
# relative to the leg's mass / m / relative to the leg's largest inertia entry / m
MIRROR_TOLERANCE = {"mass": 0.01, "com": 0.005, "inertia": 0.01, "origin": 1e-4}
AXIS_NAMES = {"JointModelRX": "x", "JointModelRY": "y", "JointModelRZ": "z"}


class UrdfError(ValueError):
    """A URDF that is not a flat-foot biped the model represents; the message says why."""


@dataclass(frozen=True)
class FlatFootLegs:
    """What the robot file says of the legs: per leg, each joint role's URDF joint, and the sole frame (a point
    foot's contact point)."""

    joints: dict            # leg -> {joint type -> URDF joint name}
    sole_frames: dict       # leg -> URDF frame name of the sole (its centre, before ``sole.offset``)
    foot: str = "flat"      # "flat": six joints a leg, ending in a sole; "point": a hip and a knee, on a point

    @property
    def required_joints(self) -> tuple[str, ...]:
        """The roles every leg has: all six above a flat sole; the hip's sagittal joint and the knee above a point
        (its hip's frontal and transverse joints optional, no ankle: a point carries no moment)."""
        return JOINT_TYPES if self.foot == "flat" else POINT_FOOT_JOINTS


@dataclass(frozen=True)
class FlatFootUrdf:
    """The body tree derived from a URDF, in the model's names, and what was measured on the way."""

    bodies: list            # dicts: name, parent, joint, type, axis, origin, mass, com, inertia
    coordinates: list       # base, then each leg's joints in chain order (model names)
    joint_types: list       # one leg's joint types in chain order (both legs share it)
    joints: dict            # model coordinate -> URDF joint
    limits: dict            # model coordinate -> {position, velocity, torque} from the URDF
    sole_origin: list       # the sole frame in the last leg body's frame (before the robot file's offset)
    segment_lengths: dict   # thigh, shank, ankle_height, hip_below_base, hip_half_width
    total_mass: float
    locked: dict            # URDF joint -> angle it is locked at
    asymmetry: dict         # :func:`mirror_asymmetry`


def read_flat_foot_urdf(urdf_path, base_link: str, legs: FlatFootLegs, locked: dict | None = None) -> FlatFootUrdf:
    """The body tree of the legs (every other joint locked: at ``locked[joint]``, else 0) of the URDF."""
    full = _build(urdf_path)
    if full.frames[1].name != base_link and base_link not in _root_links(full):
        raise UrdfError(f"base_link {base_link!r} is not the URDF's root link (the floating base must be the root)")
    leg_joints = {joint for leg in LEGS for joint in legs.joints[leg].values()}
    for joint in sorted(leg_joints):
        if not full.existJointName(joint):
            raise UrdfError(f"no joint {joint!r} (the URDF's joints: {', '.join(list(full.names)[1:])})")
    postures = _lock_postures(full, leg_joints, locked or {})
    reduced = pin.buildReducedModel(full, [full.getJointId(name) for name in postures],
                                    _reference_configuration(full, postures))
    chains = {leg: _leg_chain(reduced, legs.joints[leg], leg, legs) for leg in LEGS}
    joint_types = [joint_type for joint_type, _ in chains["right"]]
    if [joint_type for joint_type, _ in chains["left"]] != joint_types:
        raise UrdfError(f"the legs' joints follow different orders: right {joint_types}, left "
                        f"{[joint_type for joint_type, _ in chains['left']]}; the legs must be mirror images")
    bodies = [_body_dict("pelvis", None, None, reduced.inertias[0], (0.0, 0.0, 0.0))]
    coordinates, joints, limits = list(BASE_COORDINATES), {}, {}
    for leg in LEGS:
        parent = "pelvis"
        for position, (joint_type, joint_id) in enumerate(chains[leg]):
            coordinate = f"{leg}_{joint_type}"
            name = f"{leg}_{_segment(joint_types, position)}"
            origin = reduced.jointPlacements[joint_id].translation
            bodies.append(_body_dict(name, parent, coordinate, reduced.inertias[joint_id], origin,
                                     axis=JOINT_AXES[joint_type]))
            coordinates.append(coordinate)
            joints[coordinate] = reduced.names[joint_id]
            limits[coordinate] = _joint_limits(reduced, joint_id)
            parent = name
    sole_origin = {leg: _sole_origin(reduced, legs.sole_frames[leg], chains[leg][-1][1]) for leg in LEGS}
    lengths = _segment_lengths(reduced, chains["right"], sole_origin["right"], legs.foot)
    return FlatFootUrdf(
        bodies=bodies, coordinates=coordinates, joint_types=joint_types, joints=joints, limits=limits,
        sole_origin=sole_origin["right"], segment_lengths=lengths,
        total_mass=float(sum(inertia.mass for inertia in full.inertias)), locked=postures,
        asymmetry=_checked_mirror(bodies, limits, sole_origin, joints))


# ---------------------------------------------------------------------- reading the URDF
def _build(urdf_path) -> pin.Model:
    try:
        return pin.buildModelFromUrdf(str(urdf_path))
    except (RuntimeError, ValueError) as error:
        raise UrdfError(f"Pinocchio cannot read it: {' '.join(str(error).split())}") from None


def _root_links(model: pin.Model) -> set[str]:
    """The links fixed to the universe (the URDF's root link and what is welded to it)."""
    return {frame.name for frame in model.frames if frame.parentJoint == 0 and frame.type == pin.FrameType.BODY}


def _lock_postures(full: pin.Model, leg_joints: set, locked: dict) -> dict:
    """Every joint outside the legs, at its posture (0 unless ``locked`` says)."""
    unknown = sorted(set(locked) - set(full.names[1:]))
    if unknown:
        raise UrdfError(f"locked joint {unknown[0]!r} is not a joint of the URDF")
    in_legs = sorted(set(locked) & leg_joints)
    if in_legs:
        raise UrdfError(f"joint {in_legs[0]!r} is both a leg joint and locked")
    postures = {}
    for joint_id in range(1, full.njoints):
        name = full.names[joint_id]
        if name in leg_joints:
            continue
        if full.joints[joint_id].nq != 1:
            raise UrdfError(f"joint {name!r} has {full.joints[joint_id].nq} coordinates; only one-DoF joints can "
                            "be locked at an angle")
        postures[name] = float(locked.get(name, 0.0))
        if name in locked:
            _check_lock_angle(full, joint_id, postures[name])
    return postures


def _check_lock_angle(full: pin.Model, joint_id: int, angle: float) -> None:
    """A joint locked by the robot file holds an angle the URDF's joint can reach."""
    index = full.joints[joint_id].idx_q
    low, high = full.lowerPositionLimit[index], full.upperPositionLimit[index]
    if not low <= angle <= high:
        raise UrdfError(f"locked joint {full.names[joint_id]!r} at {angle:g} is outside its range "
                        f"[{low:g}, {high:g}]")


def _reference_configuration(full: pin.Model, postures: dict) -> np.ndarray:
    q = pin.neutral(full)
    for name, angle in postures.items():
        q[full.joints[full.getJointId(name)].idx_q] = angle
    return q


def _leg_chain(model: pin.Model, roles: dict, leg: str, legs: FlatFootLegs) -> list[tuple[str, int]]:
    """[(joint type, joint id)] of one leg from the base down; each joint the parent of the next."""
    missing = [joint_type for joint_type in legs.required_joints if joint_type not in roles]
    if missing:
        raise UrdfError(f"leg {leg}: no joint given for {missing[0]} (a leg on a {legs.foot} foot has "
                        f"{', '.join(legs.required_joints)})")
    ids = {joint_type: model.getJointId(name) for joint_type, name in roles.items()}
    role_of = {joint_id: joint_type for joint_type, joint_id in ids.items()}
    top = [joint_id for joint_id in ids.values() if model.parents[joint_id] == 0]
    if len(top) != 1:
        raise UrdfError(f"leg {leg}: {len(top)} of its joints hang from the base; a leg is one chain from the base")
    chain, joint_id = [], top[0]
    while True:
        chain.append((role_of[joint_id], joint_id))
        _check_joint(model, joint_id, role_of[joint_id], leg)
        below = [child for child in ids.values() if model.parents[child] == joint_id]
        if not below:
            break
        joint_id = below[0]
    if len(chain) != len(roles):
        raise UrdfError(f"leg {leg}: its joints are not one chain ({len(chain)} of {len(roles)} follow each other "
                        f"from the base: {[model.names[joint] for _, joint in chain]})")
    _check_order(chain, leg, legs.foot)
    return chain


def _check_joint(model: pin.Model, joint_id: int, joint_type: str, leg: str) -> None:
    name, axis = model.names[joint_id], JOINT_AXES[joint_type]
    found = AXIS_NAMES.get(model.joints[joint_id].shortname())
    if found != axis:
        turns = f"+{found}" if found else f"an axis other than +x, +y or +z ({model.joints[joint_id].shortname()})"
        raise UrdfError(f"leg {leg}: {joint_type} joint {name!r} turns about {turns}; a {joint_type} joint turns "
                        f"about +{axis} of its frame (give the URDF joint that does, or flip its axis and limits)")
    rotation = model.jointPlacements[joint_id].rotation
    if np.abs(rotation - np.eye(3)).max() > PLACEMENT_TOLERANCE:
        raise UrdfError(f"leg {leg}: joint {name!r}'s frame is rotated from its parent's (origin rpy); the model "
                        "needs every frame parallel to the base's at zero angles")


def _check_order(chain: list, leg: str, foot: str = "flat") -> None:
    """Hip joints first, then the knee, then the ankle joints (any order within the hip and the ankle); above a
    point foot, the hip's joints then the knee, the last."""
    types = [joint_type for joint_type, _ in chain]
    knee = types.index("knee")
    if foot == "point":
        if knee != len(types) - 1 or not set(types[:knee]) <= set(HIP_JOINTS):
            raise UrdfError(f"leg {leg}: joints in the order {types}; a leg on a point foot is its hip's joints, then "
                            "the knee")
        return
    if set(types[:3]) != set(HIP_JOINTS) or knee != 3 or set(types[4:]) != set(ANKLE_JOINTS):
        raise UrdfError(f"leg {leg}: joints in the order {types}; a leg is three hip joints, the knee, then two "
                        "ankle joints")


def _segment(joint_types: list, position: int) -> str:
    """The body a joint moves: the thigh below the hip, the shank below the knee, the foot below the ankle."""
    joint_type = joint_types[position]
    if joint_type == "knee":
        return "shank"
    if position == joint_types.index("knee") - 1:
        return "thigh"
    if position == len(joint_types) - 1:
        return "foot"
    return f"{joint_type}_link"


def _body_dict(name: str, parent, joint, inertia: pin.Inertia, origin, axis: str = "x") -> dict:
    return {"name": name, "parent": parent, "joint": joint, "axis": axis,
            "origin": [float(value) for value in origin], "mass": float(inertia.mass),
            "com": [float(value) for value in inertia.lever],
            "inertia": [[float(value) for value in row] for row in inertia.inertia]}


def _joint_limits(model: pin.Model, joint_id: int) -> dict:
    index_q, index_v = model.joints[joint_id].idx_q, model.joints[joint_id].idx_v
    return {"position": [float(model.lowerPositionLimit[index_q]), float(model.upperPositionLimit[index_q])],
            "velocity": float(model.velocityLimit[index_v]), "torque": float(model.effortLimit[index_v])}


def _sole_origin(model: pin.Model, frame_name: str, last_joint: int) -> list:
    if not model.existFrame(frame_name):
        raise UrdfError(f"no frame {frame_name!r} for the sole (a link or fixed joint of the URDF)")
    frame = model.frames[model.getFrameId(frame_name)]
    if frame.parentJoint != last_joint:
        raise UrdfError(f"sole frame {frame_name!r} does not move with {model.names[last_joint]!r}, the leg's last "
                        "joint")
    if np.abs(frame.placement.rotation - np.eye(3)).max() > PLACEMENT_TOLERANCE:
        raise UrdfError(f"sole frame {frame_name!r} is rotated from the foot's frame; give a frame parallel to it")
    return [float(value) for value in frame.placement.translation]


def _segment_lengths(model: pin.Model, chain: list, sole_origin: list, foot: str = "flat") -> dict:
    """Thigh, shank and ankle height (the sole's depth below the ankle), the hip centre's depth below the base
    and its half-width: the stepping guess's planar leg and the visuals' sizes. Above a point foot the shank ends at
    the foot (no ankle), and the hip's axes may be apart (its stepping guess is a guess)."""
    ids = [joint_id for _, joint_id in chain]
    knee_at = [joint_type for joint_type, _ in chain].index("knee")
    hip = sum((model.jointPlacements[joint_id].translation for joint_id in ids[:knee_at]), np.zeros(3))
    knee = model.jointPlacements[ids[knee_at]].translation
    if foot == "point":
        return {"thigh": float(abs(knee[2])), "shank": float(abs(sole_origin[2])), "ankle_height": 0.0,
                "hip_below_base": float(-hip[2]), "hip_half_width": float(abs(hip[1]))}
    ankle = sum((model.jointPlacements[joint_id].translation for joint_id in ids[4:]), np.zeros(3))
    for what, offset in (("the hip's joints", ids[1:3]), ("the ankle's joints", ids[5:])):
        apart = sum(np.linalg.norm(model.jointPlacements[joint_id].translation) for joint_id in offset)
        if apart > 1e-6:
            raise UrdfError(f"{what} axes do not meet ({apart:.3g} m apart); the model's leg has a spherical hip "
                            "and a two-axis ankle")
    return {"thigh": float(np.linalg.norm(knee)), "shank": float(np.linalg.norm(ankle)),
            "ankle_height": float(-sole_origin[2]), "hip_below_base": float(-hip[2]),
            "hip_half_width": float(abs(hip[1]))}


# ---------------------------------------------------------------------- mirror symmetry
def mirror_asymmetry(bodies: list, limits: dict, sole_origin: dict) -> dict:
    """How far the robot is from its own mirror image (y -> -y), which the gait's relabelling assumes: the left
    leg's largest mass difference (relative to the leg's mass), inertia difference (relative to the leg's largest
    entry), COM and joint-origin differences (m) from the right leg's mirror image; the base's COM lateral offset
    (m) and products of inertia Ixy, Iyz (relative to its largest entry); the largest difference of mirrored
    position limits (rad)."""
    worst = {"mass": 0.0, "com": 0.0, "inertia": 0.0, "origin": 0.0}
    for _, differences in _body_differences(bodies):
        worst = {key: max(value, differences.get(key, 0.0)) for key, value in worst.items()}
    worst["origin"] = max(worst["origin"], _difference(sole_origin["right"], MIRRORED @ sole_origin["left"]))
    worst["limits"] = limits_asymmetry({coordinate: spec["position"] for coordinate, spec in limits.items()})
    base = next(body for body in bodies if body["name"] == "pelvis")
    inertia = np.asarray(base["inertia"], dtype=float)
    worst["base_com_lateral"] = abs(base["com"][1])
    worst["base_inertia"] = max(abs(inertia[0, 1]), abs(inertia[1, 2])) / max(np.abs(inertia).max(), 1e-12)
    return {key: float(value) for key, value in worst.items()}


def limits_asymmetry(ranges: dict) -> float:
    """The largest difference (rad) between a right-leg joint's range and its left twin's mirrored range."""
    worst = 0.0
    for coordinate, right in ranges.items():
        if coordinate.startswith("right_"):
            joint_type = coordinate.split("_", 1)[1]
            low, high = ranges[f"left_{joint_type}"]
            mirrored = (-high, -low) if joint_type in MIRRORED_JOINT_TYPES else (low, high)
            worst = max(worst, _difference(right, mirrored))
    return float(worst)


def _body_differences(bodies: list) -> list[tuple[dict, dict]]:
    """Per left-leg body, how far it is from its right-leg body's mirror image (:func:`mirror_asymmetry`'s
    measures)."""
    by_name = {body["name"]: body for body in bodies}
    right_bodies = [body for name, body in by_name.items() if name.startswith("right_")]
    # relative to the leg's largest entry: a light hip link's unmirrored products of inertia (TALOS's, 1e-4 kg m^2)
    # do not make a leg another leg
    inertia_scale = max(max(np.abs(body["inertia"]).max() for body in right_bodies), 1e-12)
    mass_scale = max(sum(body["mass"] for body in right_bodies), 1e-9)
    pairs = []
    for right in right_bodies:
        left = by_name["left_" + right["name"].split("_", 1)[1]]
        pairs.append((left, {
            "mass": abs(right["mass"] - left["mass"]) / mass_scale,
            "com": _difference(right["com"], MIRRORED @ left["com"]),
            "inertia": _difference(right["inertia"], MIRRORED @ np.array(left["inertia"]) @ MIRRORED) / inertia_scale,
            "origin": _difference(right["origin"], MIRRORED @ left["origin"])}))
    return pairs


def _checked_mirror(bodies: list, limits: dict, sole_origin: dict, joints: dict) -> dict:
    """:func:`mirror_asymmetry`, refused beyond MIRROR_TOLERANCE (the joint ranges are checked on the robot file's
    final ranges, :mod:`hzd_core.flat_foot.robot_file`)."""
    asymmetry = mirror_asymmetry(bodies, limits, sole_origin)
    for key, tolerance in MIRROR_TOLERANCE.items():
        if asymmetry[key] > tolerance:
            where = next((f"the link joint {joints[left['joint']]!r} moves" for left, differences
                          in _body_differences(bodies) if differences[key] > tolerance), "the sole frames")
            raise UrdfError(f"the left leg is not the right leg's mirror image: {key} differs by "
                            f"{asymmetry[key]:.3g} (at most {tolerance:g}) at {where}; the gait swaps the legs every "
                            "step")
    for key, tolerance, what in (("base_com_lateral", MIRROR_TOLERANCE["com"], "its COM is {:.3g} m to the side"),
                                 ("base_inertia", MIRROR_TOLERANCE["inertia"],
                                  "its products of inertia Ixy, Iyz are {:.3g} of its largest entry")):
        if asymmetry[key] > tolerance:
            raise UrdfError(f"the base (with the locked joints, at their angles) is not its own mirror image: "
                            f"{what.format(asymmetry[key])} (at most {tolerance:g}); the gait swaps the legs every "
                            "step, so lock the upper body in a symmetric posture")
    return asymmetry


def _difference(first, second) -> float:
    return float(np.abs(np.asarray(first, dtype=float) - np.asarray(second, dtype=float)).max())
