"""Robot description files of the planar point-foot family: a planar biped from its own URDF (the format:
docs/robots.md; any family's file is loaded by :func:`hzd_core.models.robot_files.load_robot_file`).

:func:`read_robot_file` validates the file (a one-line :class:`RobotFileError` naming the key) and reads
the URDF with :mod:`hzd_core.planar.urdf`, which derives the planar model's numbers from its
inertials and joint origins. :func:`load` writes them as a parameter file in the schema of the
packaged robots' (``amber3m.yaml``), so that the planar model, its NLP, its MuJoCo simulation and the
controller read it unchanged; checks the model built from it against Pinocchio on the URDF itself; and
registers the robot for this process (:func:`hzd_core.robots.register`), on AMBER-3M's motor-board protocol
(``amber_udp``; the board's numbers in ``transmission``, :func:`default_board`). Every process that uses its
gaits loads the file (hzd-plan, planner_node's ``robot_files``, controller_node's ``robot_file``, sim_board's
``--robot-file``); :func:`check_planned_on` refuses a gait planned before the robot file or its URDF changed.

The parameter file's model coordinates are the planar model's (``x, z, pitch, q_hipR, q_kneeR, q_hipL,
q_kneeL``; R is the stance leg), its ``robot_file`` section maps them to the URDF's joints (with the sign
of each joint's axis) and records the SHA-256 of the robot file and of the URDF: a gait's ``model_sha256``
(the parameter file's hash) changes when either does, and the planner copies the two paths and hashes
into the gait's ``metrics.robot_file``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from hzd_core import robots
from hzd_core.models.packaged import planar_biped
from hzd_core.models.robot_file_common import (
    Keys,
    LoadedRobot,
    ReadRobotFile,
    RobotFileError,
    check_keys,
    checked_dynamics,
    controller_gains,
    merged,
    read_yaml,
    resolved_path,
    robot_name,
    source_record,
    urdf_bytes,
    urdf_path,
    write_model_file,
)
from hzd_core.planar.model import amber_model
from hzd_core.planar.urdf import Leg, PlanarUrdf, PlaneFrame, UrdfError, dynamics_difference, read_planar_urdf
from hzd_core.planning import MAX_NODES

FAMILY = "planar_point_foot"
COORDINATES = ("x", "z", "pitch", "q_hipR", "q_kneeR", "q_hipL", "q_kneeL")
LEG_COORDINATES = {"stance": ("q_hipR", "q_kneeR"), "swing": ("q_hipL", "q_kneeL")}
FEET = ("right_foot", "left_foot")          # the model's stance and swing feet (the simulators' names)
LEGS = ("right", "left")
REQUIRED_KEYS = ("name", "family", "urdf", "base_link", "legs", "stance_leg")
OPTIONAL_KEYS = ("label", "frame", "gravity", "transmission", "limits", "optimization_bounds", "reference_gait",
                 "num_nodes", "controller", "safety")
HARDWARE = "amber_udp"                      # every planar robot file's: the board for four joints and a boom
BOARD_KEYS = ("joint_torque_per_amp", "max_current", "encoder_counts_per_rev", "torso_encoder_counts_per_rev",
              "torso_encoder_reduction")          # the motor board's (amber_udp) numbers, amber3m.yaml's keys
COUNT_KEYS = ("encoder_counts_per_rev", "torso_encoder_counts_per_rev")
DYNAMICS_STATES = 8


@dataclass(frozen=True)
class RobotFile(ReadRobotFile):
    """A validated planar robot file and what was derived from its URDF (``parameters``: the planar model's parameter
    file, amber3m.yaml's schema)."""

    urdf: PlanarUrdf
    joints: dict                       # model coordinate -> URDF joint


def read_robot_file(path) -> RobotFile:
    """Validate the robot file at ``path`` and derive its planar model's parameters from its URDF."""
    path = resolved_path(path)
    data, raw = _read_yaml(path)
    try:
        return _read(path, data, raw)
    except UrdfError as error:
        raise RobotFileError(f"{path}: urdf {data['urdf']}: {error}") from None


def load(path, directory=None) -> LoadedRobot:
    """Read the planar robot file, write its parameter file (``directory``, default :func:`model_dir`), check the
    model against Pinocchio on its URDF, and register the robot under its name for this process."""
    robot_file = read_robot_file(path)
    model_file = write_model_file(robot_file, directory)
    dynamics = check_dynamics(robot_file, model_file)
    try:
        robot = robots.register(_descriptor(robot_file, model_file))
    except ValueError as error:
        raise RobotFileError(f"{robot_file.path}: name: {error}") from None
    return LoadedRobot(robot=robot, source=robot_file, dynamics=dynamics)


def check_dynamics(robot_file: RobotFile, model_file) -> dict:
    """The largest mass-matrix and bias differences between the model built from ``model_file`` and Pinocchio
    on the URDF, at random states; RobotFileError when they are not equal to rounding (a URDF feature the
    derivation missed)."""
    return checked_dynamics(robot_file, measure_dynamics(robot_file, model_file), "planar model")


def measure_dynamics(robot_file: RobotFile, model_file, count: int = DYNAMICS_STATES, seed: int = 0) -> dict:
    """``{mass_matrix, bias, scale}``: the largest differences (and entries) over ``count`` random states."""
    model = amber_model(str(model_file))
    return dynamics_difference(robot_file.urdf, model, robot_file.joints, random_states(count, seed))


def random_states(count: int, seed: int):
    """(q, dq) pairs: base within 0.5 m, pitch within 0.3 rad, joints within 1 rad, rates up to 3 per second."""
    rng = np.random.default_rng(seed)
    for _ in range(count):
        q = np.concatenate([rng.uniform(-0.5, 0.5, 2), rng.uniform(-0.3, 0.3, 1), rng.uniform(-1.0, 1.0, 4)])
        yield q, rng.uniform(-3.0, 3.0, len(COORDINATES))


def evaluation_defaults(gait) -> dict:
    """The robot file's controller gains for simulated runs of ``gait`` (its parameter file's ``controller``)."""
    with open(gait.model_file) as handle:
        return dict((yaml.safe_load(handle) or {}).get("controller") or {})


# ---------------------------------------------------------------------- reading
def _read_yaml(path: Path) -> tuple[dict, bytes]:
    data, raw = read_yaml(path)
    check_keys(path, data, REQUIRED_KEYS, OPTIONAL_KEYS)
    return data, raw


def _read(path: Path, data: dict, raw: bytes) -> RobotFile:
    keys = Keys(path)
    name = robot_name(keys, data["name"])
    if data["family"] != FAMILY:
        raise keys.error("family", f"{data['family']!r} is not a family robot files describe (only {FAMILY!r})")
    urdf_file = urdf_path(keys, path, data["urdf"])
    urdf_raw = urdf_bytes(keys, urdf_file)
    legs = _legs(keys, data["legs"], data["stance_leg"])
    frame = _frame(keys, data.get("frame") or {})
    gravity = keys.number("gravity", data.get("gravity", 9.81), positive=True)
    base_link = keys.string("base_link", data["base_link"])
    urdf = read_planar_urdf(urdf_raw.decode("utf-8", errors="replace"), base_link, legs, frame, gravity)
    joints = _coordinate_joints(legs)
    source = {**source_record(path, raw, urdf_file, urdf_raw), **_urdf_map(base_link, legs, urdf, joints)}
    parameters = _parameters(keys, data, name, gravity, urdf, joints, source)
    return RobotFile(path=path, sha256=source["sha256"], urdf_path=urdf_file, urdf_sha256=source["urdf_sha256"],
                     name=name, label=str(data.get("label") or name), parameters=parameters, urdf=urdf, joints=joints)


def _urdf_map(base_link: str, legs: dict[str, Leg], urdf: PlanarUrdf, joints: dict) -> dict:
    """Where the model's coordinates and feet are in the URDF (the joint's sign: URDF angle = sign * model's)."""
    return {"base_link": base_link,
            "joints": {coordinate: {"joint": joint, "sign": urdf.signs[joint]} for coordinate, joint in joints.items()},
            "feet": dict(zip(FEET, (leg.foot for leg in legs.values()), strict=True))}


def _legs(keys: Keys, value, stance) -> dict[str, Leg]:
    """The two legs, stance leg first (the model's R coordinates)."""
    value = keys.mapping("legs", value, LEGS)
    legs = {}
    for side in LEGS:
        if side not in value:
            raise keys.error("legs", f"missing leg {side!r} (legs: right and left, each with hip, knee and foot)")
        leg = keys.mapping(f"legs.{side}", value[side], ("hip", "knee", "foot"))
        names = {part: keys.string(f"legs.{side}.{part}", leg.get(part)) for part in ("hip", "knee", "foot")}
        legs[side] = Leg(**names)
    if stance not in LEGS:
        raise keys.error("stance_leg", f"{stance!r} is not one of {', '.join(LEGS)}")
    swing = LEGS[1 - LEGS.index(stance)]
    return {stance: legs[stance], swing: legs[swing]}


def _frame(keys: Keys, value) -> PlaneFrame:
    value = keys.mapping("frame", value, ("forward", "up"))
    try:
        return PlaneFrame.from_names(str(value.get("forward", "+x")), str(value.get("up", "+z")))
    except UrdfError as error:
        raise keys.error("frame", str(error)) from None


def _coordinate_joints(legs: dict[str, Leg]) -> dict[str, str]:
    stance, swing = legs.values()
    return {**dict(zip(LEG_COORDINATES["stance"], (stance.hip, stance.knee), strict=True)),
            **dict(zip(LEG_COORDINATES["swing"], (swing.hip, swing.knee), strict=True))}


# ---------------------------------------------------------------------- the parameter file
def _parameters(keys: Keys, data: dict, name: str, gravity: float, urdf: PlanarUrdf, joints: dict,
                source: dict) -> dict:
    limits = _limits(keys, data.get("limits") or {}, urdf, joints)
    leg_length = urdf.links["thigh"]["length"] + urdf.links["shin"]["length"]
    mass = urdf.links["torso"]["mass"] + 2 * (urdf.links["thigh"]["mass"] + urdf.links["shin"]["mass"])
    parameters = {
        "name": name, "coordinates": list(COORDINATES), "actuated": list(COORDINATES[3:]), "gravity": gravity,
        **urdf.links,
        "transmission": _transmission(keys, data.get("transmission") or {}, limits["torque"]),
        "limits": limits,
        "optimization_bounds": _bounds(keys, data.get("optimization_bounds") or {},
                                       default_bounds(leg_length, mass, gravity, limits)),
        "contact": {"type": "point", "stance_foot": FEET[0], "swing_foot": FEET[1]},
        "reference_gait": merged(keys, "reference_gait", data.get("reference_gait") or {},
                                  default_reference_gait(leg_length)),
        "robot_file": source,
    }
    if "num_nodes" in data:
        parameters["num_nodes"] = keys.node_count("num_nodes", data["num_nodes"], MAX_NODES)
    if data.get("controller"):
        parameters["controller"] = controller_gains(keys, data["controller"])
    if data.get("safety"):
        parameters["safety"] = _safety(keys, data["safety"])
    return parameters


def default_bounds(leg_length: float, mass: float, gravity: float, limits: dict) -> dict:
    """The NLP bounds a robot file may leave out: amber3m.yaml's and rabbit.yaml's, scaled by the leg (speed by
    Froude number, 0.1..0.4 of sqrt(g L) as both robots'), the weight (ground force) and the joint limits (the
    knee's 10..80 degrees of flexion within its range; None where they do not meet)."""
    froude_speed, velocity = math.sqrt(gravity * leg_length), limits["velocity"]
    low, high = limits["position"][LEG_COORDINATES["stance"][1]]
    knee = [max(low, math.radians(10.0)), min(high, math.radians(80.0))]
    return {"knee": knee if knee[0] < knee[1] else None, "joint_velocity": [-velocity, velocity],
            "stance_grf": [-4.0 * mass * gravity, 4.0 * mass * gravity], "friction_coefficient": 0.6,
            "step_time": [0.3, 1.2], "hip_forward_velocity": [0.1 * froude_speed, 0.4 * froude_speed],
            "pitch": [-0.05, 0.3], "swing_clearance": 0.0375 * leg_length, "swing_margin": 0.005,
            "min_normal_force_fraction": 0.2}


def default_reference_gait(leg_length: float) -> dict:
    """The NLP's initial guess a robot file may leave out: a step of half the leg's length in 0.6 s."""
    return {"step_duration": 0.6, "p_hip_range": [-0.25 * leg_length, 0.25 * leg_length], "bezier_degree": 5,
            "pd_gains": {"kp": 400.0, "kd": 4.0}}


def _bounds(keys: Keys, given: dict, defaults: dict) -> dict:
    bounds = merged(keys, "optimization_bounds", given, defaults)
    if bounds["knee"] is None:
        raise keys.error("optimization_bounds.knee", "the knee's range holds no flexion of 10..80 degrees (a knee "
                         "bending the other way?): give the knee's bounds in the model's angles")
    return bounds


def _transmission(keys: Keys, value, torque_limit: float) -> dict:
    """Gear ratio and rotor inertia (URDF has no field for them): armature ng^2 Ir on every leg joint; none by
    default. Then the motor board's numbers (its protocol carries currents and encoder counts, see
    :func:`default_board`)."""
    value = keys.mapping("transmission", value, ("gear_ratio", "rotor_inertia", *BOARD_KEYS))
    board = {**default_board(torque_limit), **{key: value[key] for key in BOARD_KEYS if key in value}}
    return {"gear_ratio": keys.number("transmission.gear_ratio", value.get("gear_ratio", 1.0), positive=True),
            "rotor_inertia": keys.number("transmission.rotor_inertia", value.get("rotor_inertia", 0.0),
                                         non_negative=True),
            **{key: _board_number(keys, key, board[key]) for key in BOARD_KEYS}}


def default_board(torque_limit: float) -> dict:
    """The motor board a robot file may leave out: one that takes the joint torque itself as its current setpoint
    (1 N m per A, the current limit at the torque limit) and reads AMBER-3M's encoders (8192 counts per motor
    revolution through the gear, the torso's through 3:1). A simulated board needs nothing else; a real one needs
    its own numbers."""
    return {"joint_torque_per_amp": 1.0, "max_current": torque_limit, "encoder_counts_per_rev": 8192,
            "torso_encoder_counts_per_rev": 8192, "torso_encoder_reduction": 3.0}


def _board_number(keys: Keys, key: str, value):
    where = f"transmission.{key}"
    return keys.counts(where, value) if key in COUNT_KEYS else keys.number(where, value, positive=True)


def _limits(keys: Keys, value, urdf: PlanarUrdf, joints: dict) -> dict:
    """Position ranges per model coordinate (the URDF's, or the robot file's by URDF joint name, in the URDF's
    sign), and one velocity and torque limit for every joint (the smallest of the URDF's unless given)."""
    value = keys.mapping("limits", value, ("position", "velocity", "torque"))
    overrides = keys.mapping("limits.position", value.get("position") or {}, tuple(joints.values()))
    position = {}
    for coordinate, joint in joints.items():
        urdf_limits = urdf.limits[joint]
        if joint in overrides:
            low, high = keys.pair(f"limits.position.{joint}", overrides[joint])
        elif urdf_limits["lower"] is None:
            raise keys.error("limits.position", f"joint {joint!r} has no position limits in the URDF; give them here")
        else:
            low, high = urdf_limits["lower"], urdf_limits["upper"]
        sign = urdf.signs[joint]
        position[coordinate] = [low + 0.0, high + 0.0] if sign > 0 else [-high + 0.0, -low + 0.0]
    _check_same_ranges(keys, position, joints)
    return {"position": position,
            "velocity": _scalar_limit(keys, value, "velocity", urdf, joints),
            "torque": _scalar_limit(keys, value, "torque", urdf, joints)}


def _check_same_ranges(keys: Keys, position: dict, joints: dict) -> None:
    """The reset map swaps the legs, so each joint's range must be the other leg's (in the model's sign)."""
    for stance, swing in zip(LEG_COORDINATES["stance"], LEG_COORDINATES["swing"], strict=True):
        if not np.allclose(position[stance], position[swing], rtol=0, atol=1e-9):
            raise keys.error("limits.position", f"{joints[stance]} {position[stance]} and {joints[swing]} "
                             f"{position[swing]} differ (as the model's angles, about the plane normal); the legs "
                             "swap roles every step, so their ranges must be equal")


def _scalar_limit(keys: Keys, value: dict, key: str, urdf: PlanarUrdf, joints: dict) -> float:
    if key in value:
        return keys.number(f"limits.{key}", value[key], positive=True)
    urdf_key = "effort" if key == "torque" else key
    limits = {joint: urdf.limits[joint][urdf_key] for joint in joints.values()}
    joint = min(limits, key=limits.get)
    if not limits[joint] > 0 or not math.isfinite(limits[joint]):
        raise keys.error(f"limits.{key}", f"joint {joint!r} has no {urdf_key} limit in the URDF; give limits.{key}")
    return float(limits[joint])


def _safety(keys: Keys, value) -> dict:
    names = ("pitch", "q_hip", "q_knee", *COORDINATES[3:])
    value = keys.mapping("safety", value, names)
    return {key: keys.pair(f"safety.{key}", bounds) for key, bounds in value.items()}


def _descriptor(robot_file: RobotFile, model_file: Path) -> robots.Robot:
    """A planar biped like the packaged ones, on AMBER-3M's motor-board protocol (``amber_udp``: the board's
    numbers are the parameter file's ``transmission``). No lockstep protocol pair: AMBER's builds its driver
    from amber3m.yaml, not from this robot's parameter file."""
    return planar_biped(robot_file.name, robot_file.label, model_file, hardware=HARDWARE, protocol="",
                        evaluation_controller="hzd_core.planar.robot_file:evaluation_defaults")
