"""Robot files of the flat-foot 3D family: a floating-base biped on flat soles from its own URDF (docs/robots.md).

    name: talos_legs
    family: flat_foot_3d
    urdf: talos_reduced.urdf              # relative to this file
    base_link: base_link                  # the URDF's root link: the floating base
    legs:                                 # each role's URDF joint, and the sole frame (on the last joint)
      right: {hip_transverse: leg_right_1_joint, ..., sole_frame: right_sole_link}
      left: {...}
    sole: {length: 0.21, width: 0.138}    # the flat sole around the sole frame (forward: its centre's offset)

A floating-base biped on point feet (``family: point_foot_3d``: each leg its hip's joints and a knee, the
``sole_frame`` its contact point, no ``sole``) is read by the same code: the gait NLP, the model and the checks
take the foot's contact (:attr:`hzd_core.flat_foot.model.FlatFootModel.foot`).

Every joint outside the legs is locked (at 0, or at ``locked``'s angle): a humanoid's upper body becomes part of
the base. :func:`read_flat_foot_robot_file` validates the file (a one-line
:class:`~hzd_core.models.robot_file_common.RobotFileError` naming the key), derives the body tree with
:mod:`hzd_core.flat_foot.urdf`, and returns the parameter file :mod:`hzd_core.flat_foot.robot`
builds the model from; :func:`load_flat_foot_robot_file` writes it (named by its content), checks the model's
CasADi dynamics against Pinocchio on the original URDF, and registers the robot for this process.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin

from hzd_core import robots
from hzd_core.atalante.model import load_parameters
from hzd_core.control.point_foot_balance import BALANCE_KEYS, BalanceSettings
from hzd_core.flat_foot.model import CONTACT_TYPES, JOINT_AXES
from hzd_core.flat_foot.robot import actuator, flat_foot_model
from hzd_core.flat_foot.symbolic import AtalanteSymbolic
from hzd_core.flat_foot.urdf import (
    HIP_JOINTS,
    LEGS,
    FlatFootLegs,
    FlatFootUrdf,
    UrdfError,
    limits_asymmetry,
    read_flat_foot_urdf,
)
from hzd_core.flat_foot.urdf_check import floating_model, verify_flat_foot_gait
from hzd_core.models.packaged import ATALANTE
from hzd_core.models.robot_file_common import (
    CONTROLLER_GAINS,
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
from hzd_core.plan_result import OUTPUT_CONSTRAINTS
from hzd_core.robots import FLAT_FOOT_3D, POINT_FOOT_3D, Robot

FAMILY = "flat_foot_3d"
POINT_FAMILY = "point_foot_3d"
FOOT = {FAMILY: "flat", POINT_FAMILY: "point"}            # a robot file's family -> its feet
DESCRIPTOR_FAMILY = {"flat": FLAT_FOOT_3D, "point": POINT_FOOT_3D}
REQUIRED_KEYS = ("name", "family", "urdf", "base_link", "legs")
OPTIONAL_KEYS = ("label", "gravity", "locked", "transmission", "limits", "standing", "friction_coefficient",
                 "optimization_bounds", "controller")
LEG_KEYS = (*JOINT_AXES, "sole_frame")
DEFAULT_STANDING = {"hip_sagittal": -0.15, "knee": 0.3, "ankle_sagittal": -0.15}
DEFAULT_FRICTION = 0.8
DEFAULT_SOLE_THICKNESS = 0.02
# Every flat-foot robot file's robot runs on the exoskeleton's motor-driver protocol (12 current-commanded drives and
# a state estimate of the base): the one flat-foot bridge of the stack, built from the drives' numbers below.
HARDWARE, PROTOCOL = ATALANTE.hardware, ATALANTE.protocol
PER_JOINT_DRIVE_KEYS = ("joint_torque_per_amp", "max_current")          # a number, or URDF joint -> number
DRIVE_KEYS = (*PER_JOINT_DRIVE_KEYS, "encoder_counts_per_rev", "current_rate_limit")
TRANSMISSION_KEYS = ("gear_ratio", "rotor_inertia", *DRIVE_KEYS)
DEFAULT_TORQUE_PER_AMP = 1.0               # N m per A: the setpoint is the joint torque itself
INT32_MAX = 2**31 - 1                      # the protocol's encoder counts are signed 32-bit


@dataclass(frozen=True)
class FlatFootRobotFile(ReadRobotFile):
    """A validated flat-foot robot file and what was derived from its URDF (``parameters``: the derived parameter
    file of :mod:`hzd_core.flat_foot.robot`)."""

    urdf: FlatFootUrdf


def read_flat_foot_robot_file(path) -> FlatFootRobotFile:
    """Validate the robot file at ``path`` and derive its model's parameter file from its URDF."""
    path = resolved_path(path)
    data, raw = read_yaml(path)
    keys = Keys(path)
    foot = FOOT.get(data.get("family"), "flat")
    if foot == "point" and "sole" in data:
        raise keys.error("sole", "a point foot has no sole (its sole_frame is the contact point)")
    check_keys(path, data, (*REQUIRED_KEYS, "sole") if foot == "flat" else REQUIRED_KEYS, OPTIONAL_KEYS)
    name = robot_name(keys, data["name"])
    urdf_file = urdf_path(keys, path, data["urdf"])
    urdf_raw = urdf_bytes(keys, urdf_file)
    legs = _legs(keys, data["legs"], foot)
    base_link = keys.string("base_link", data["base_link"])
    locked = _locked(keys, data.get("locked") or {})
    try:
        urdf = read_flat_foot_urdf(urdf_file, base_link, legs, locked)
    except UrdfError as error:
        raise RobotFileError(f"{path}: urdf {data['urdf']}: {error}") from None
    source = {**source_record(path, raw, urdf_file, urdf_raw), "base_link": base_link, "joints": urdf.joints,
              "locked": urdf.locked, "sole_frames": legs.sole_frames}
    parameters = _parameters(keys, data, name, urdf, source, foot)
    return FlatFootRobotFile(path=path, sha256=source["sha256"], urdf_path=urdf_file,
                             urdf_sha256=source["urdf_sha256"], name=name, label=str(data.get("label") or name),
                             parameters=parameters, urdf=urdf)


def descriptor(robot_file: FlatFootRobotFile, model_file: Path) -> Robot:
    """A flat-foot biped like the packaged exoskeleton: its NLP, its MuJoCo simulation and evaluation engine, and
    the exoskeleton's motor-driver protocol (``atalante_udp``, its lockstep pair ``atalante``), whose drives'
    numbers are the parameter file's ``actuators`` and ``drivers``. A point-foot biped has the same NLP,
    simulation and engine, and no hardware: no driver here speaks to one (the controller node then says so)."""
    family = DESCRIPTOR_FAMILY[robot_file.parameters["contact"]["foot"]]
    hardware, protocol = (HARDWARE, PROTOCOL) if family == FLAT_FOOT_3D else ("", "")
    return Robot(
        name=robot_file.name, family=family, label=robot_file.label, model_file=model_file,
        planner="hzd_core.flat_foot.planning", model="hzd_core.flat_foot.robot:model",
        simulation="hzd_core.flat_foot.mujoco:FlatFootMujocoSim",
        engines={"mujoco": "hzd_core.evaluation.engines:AtalanteEngine"},
        description="hzd_core.flat_foot.robot:description", base_link="pelvis", hardware=hardware,
        protocol=protocol,
        controller="hzd_core.flat_foot.robot:controller_settings",
        evaluation_controller="hzd_core.flat_foot.robot:evaluation_defaults")


def load(path, directory=None) -> LoadedRobot:
    """Read the flat-foot robot file, write its parameter file (``directory``, default
    :func:`~hzd_core.models.robot_file_common.model_dir`), check the model against Pinocchio on its URDF, and
    register the robot under its name for this process."""
    robot_file = read_flat_foot_robot_file(path)
    model_file = write_model_file(robot_file, directory)
    dynamics = check_dynamics(robot_file, model_file)
    return LoadedRobot(robot=register(robot_file, model_file), source=robot_file, dynamics=dynamics)


def register(robot_file: FlatFootRobotFile, model_file: Path) -> Robot:
    try:
        return robots.register(descriptor(robot_file, model_file))
    except ValueError as error:
        raise RobotFileError(f"{robot_file.path}: name: {error}") from None


# ---------------------------------------------------------------------- reading
def _legs(keys: Keys, value, foot: str = "flat") -> FlatFootLegs:
    value = keys.mapping("legs", value, LEGS)
    joints, soles = {}, {}
    required = (*FlatFootLegs({}, {}, foot).required_joints, "sole_frame")
    allowed = LEG_KEYS if foot == "flat" else (*HIP_JOINTS, "knee", "sole_frame")
    for leg in LEGS:
        if leg not in value:
            raise keys.error("legs", f"missing leg {leg!r} (legs: right and left, each with {', '.join(required)})")
        spec = keys.mapping(f"legs.{leg}", value[leg], allowed)
        missing = [key for key in required if key not in spec]
        if missing:
            raise keys.error(f"legs.{leg}", f"missing {missing[0]!r} (a leg names {', '.join(required)})")
        joints[leg] = {joint_type: keys.string(f"legs.{leg}.{joint_type}", spec[joint_type])
                       for joint_type in JOINT_AXES if joint_type in spec}
        soles[leg] = keys.string(f"legs.{leg}.sole_frame", spec["sole_frame"])
    names = [name for leg in LEGS for name in joints[leg].values()]
    repeated = sorted({name for name in names if names.count(name) > 1})
    if repeated:
        raise keys.error("legs", f"joint {repeated[0]!r} is named for two roles")
    if foot == "point" and set(joints["right"]) != set(joints["left"]):
        raise keys.error("legs", f"the legs name different joints ({sorted(joints['right'])} and "
                         f"{sorted(joints['left'])}); the gait swaps them every step")
    return FlatFootLegs(joints=joints, sole_frames=soles, foot=foot)


def _locked(keys: Keys, value) -> dict:
    if not isinstance(value, dict):
        raise keys.error("locked", f"expected a mapping of URDF joint -> angle, got {value!r}")
    return {keys.string("locked", joint): keys.number(f"locked.{joint}", angle) for joint, angle in value.items()}


def _parameters(keys: Keys, data: dict, name: str, urdf: FlatFootUrdf, source: dict, foot: str) -> dict:
    gravity = keys.number("gravity", data.get("gravity", 9.81), positive=True)
    sole = _sole(keys, data["sole"], urdf) if foot == "flat" else _point(urdf)
    lengths = urdf.segment_lengths
    transmission = keys.mapping("transmission", data.get("transmission") or {}, TRANSMISSION_KEYS)
    actuators = _actuators(keys, data, urdf, transmission)
    parameters = {
        "name": name, "family": data["family"], "gravity": gravity, "coordinates": urdf.coordinates, "legs": list(LEGS),
        "joint_types": urdf.joint_types, "bodies": urdf.bodies,
        "actuators": actuators, "drivers": _drivers(keys, transmission, actuators),
        "geometry": {"sole": sole, "ankle_height": -urdf.sole_origin[2],
                     "hip_half_width": lengths["hip_half_width"]},
        "segment_lengths": {key: lengths[key] for key in ("thigh", "shank", "ankle_height", "hip_below_base")},
        "standing": _standing(keys, data.get("standing") or {}, urdf.joint_types),
        "contact": {"type": CONTACT_TYPES[foot], "foot": foot,
                    "stance_foot": "right_sole", "swing_foot": "left_sole",
                    "friction_coefficient": keys.number("friction_coefficient",
                                                        data.get("friction_coefficient", DEFAULT_FRICTION),
                                                        positive=True)},
        "optimization_bounds": _bounds(keys, data.get("optimization_bounds") or {}, default_bounds(lengths, sole)),
        "mirror_asymmetry": urdf.asymmetry, "total_mass": urdf.total_mass,  # ranges: checked in _actuators
        "robot_file": source,
    }
    if data.get("controller"):
        controller = dict(keys.mapping("controller", data["controller"], (*CONTROLLER_GAINS, "balance")))
        balance = controller.pop("balance", None)
        parameters["controller"] = controller_gains(keys, controller)
        if balance is not None:
            parameters["balance"] = _balance(keys, balance, foot)
    return parameters


def _balance(keys: Keys, value, foot: str) -> dict:
    """The point-foot balance's settings (hzd_core.control.point_foot_balance.BalanceSettings)."""
    if foot != "point":
        raise keys.error("controller.balance", "only a point-foot robot balances (a flat sole's stance holds the base "
                         "itself): remove it")
    value = keys.mapping("controller.balance", value, BALANCE_KEYS)
    settings = {key: keys.number(f"controller.balance.{key}", value[key]) for key in BALANCE_KEYS
                if key in value and key != "placement_window"}
    if "placement_window" in value:
        window = value["placement_window"]
        if not isinstance(window, list) or len(window) != 2:
            raise keys.error("controller.balance.placement_window", f"expected [start, end] (phases), got {window!r}")
        settings["placement_window"] = [keys.number("controller.balance.placement_window", phase) for phase in window]
    try:
        BalanceSettings(**settings)
    except ValueError as error:
        raise keys.error("controller.balance", str(error)) from None
    return settings


def _bounds(keys: Keys, given: dict, defaults: dict) -> dict:
    bounds = merged(keys, "optimization_bounds", given, defaults)
    length, duration = bounds["default_step_length"], bounds["default_step_duration"]
    for key, value, (low, high) in (("default_step_length", length, bounds["step_length"]),
                                    ("default_step_duration", duration, bounds["step_time"]),
                                    ("default speed (default_step_length / default_step_duration)", length / duration,
                                     bounds["speed"])):
        if not low <= value <= high:
            raise keys.error(f"optimization_bounds.{key}", f"{value:g} is outside its range [{low:g}, {high:g}] (a "
                             "request without targets plans the default step)")
    if bounds["output_constraint"] not in OUTPUT_CONSTRAINTS:
        raise keys.error("optimization_bounds.output_constraint", f"{bounds['output_constraint']!r} is not one of "
                         f"{', '.join(OUTPUT_CONSTRAINTS)}")
    return bounds


def _sole(keys: Keys, value, urdf: FlatFootUrdf) -> dict:
    value = keys.mapping("sole", value, ("length", "width", "thickness", "forward"))
    for key in ("length", "width"):
        if key not in value:
            raise keys.error("sole", f"missing {key!r} (the flat sole: length, width; thickness, forward optional)")
    if abs(urdf.sole_origin[1]) > 1e-9:
        raise keys.error("legs", f"the sole frame sits {urdf.sole_origin[1]:.3g} m to the side of the ankle; give a "
                         "frame under it")
    return {"length": keys.number("sole.length", value["length"], positive=True),
            "width": keys.number("sole.width", value["width"], positive=True),
            "thickness": keys.number("sole.thickness", value.get("thickness", DEFAULT_SOLE_THICKNESS), positive=True),
            "centre_forward": urdf.sole_origin[0] + keys.number("sole.forward", value.get("forward", 0.0))}


def _point(urdf: FlatFootUrdf) -> dict:
    """A point foot as a sole of no size at the contact frame (its lateral offset the right leg's; mirrored)."""
    return {"length": 0.0, "width": 0.0, "thickness": 0.0, "centre_forward": urdf.sole_origin[0],
            "centre_lateral": urdf.sole_origin[1]}


def _actuators(keys: Keys, data: dict, urdf: FlatFootUrdf, transmission: dict) -> dict:
    """Per model joint: the URDF's limits (overridden by ``limits`` per URDF joint), gear ratio and rotor inertia
    (``transmission``: the URDF has no field for them; armature = gear^2 rotor inertia), and its drive's torque per
    ampere and current limit (``transmission``; by default a drive that takes the joint torque itself as its current
    setpoint, 1 N m per A, its current limit at the torque limit: a simulated robot needs no more, a real one needs
    its drives' own numbers)."""
    gear = keys.number("transmission.gear_ratio", transmission.get("gear_ratio", 1.0), positive=True)
    rotor = keys.number("transmission.rotor_inertia", transmission.get("rotor_inertia", 0.0), non_negative=True)
    overrides = keys.mapping("limits", data.get("limits") or {}, tuple(urdf.joints.values()))
    drives = {key: _per_joint(keys, transmission, key, tuple(urdf.joints.values())) for key in PER_JOINT_DRIVE_KEYS}
    actuators = {}
    for coordinate, joint in urdf.joints.items():
        limits = dict(urdf.limits[coordinate])
        given = keys.mapping(f"limits.{joint}", overrides.get(joint) or {}, ("position", "velocity", "torque"))
        if "position" in given:
            limits["position"] = keys.pair(f"limits.{joint}.position", given["position"])
        for key in ("velocity", "torque"):
            if key in given:
                limits[key] = keys.number(f"limits.{joint}.{key}", given[key], positive=True)
            if not np.isfinite(limits[key]) or limits[key] <= 0:
                raise keys.error(f"limits.{joint}", f"the URDF gives joint {joint!r} no {key} limit; give one here")
        torque_per_amp = drives["joint_torque_per_amp"].get(joint, DEFAULT_TORQUE_PER_AMP)
        max_current = drives["max_current"].get(joint, limits["torque"] / torque_per_amp)
        if not np.isfinite(max_current):
            raise keys.error("transmission.joint_torque_per_amp", f"{torque_per_amp!r} N m per A puts joint "
                             f"{joint!r}'s current limit at {max_current} A; give max_current")
        actuators[coordinate] = {**limits, "gear_ratio": gear, "rotor_inertia": rotor, "torque_per_amp": torque_per_amp,
                                 "max_current": max_current}
    asymmetry = limits_asymmetry({coordinate: spec["position"] for coordinate, spec in actuators.items()})
    if asymmetry > 1e-6:
        raise keys.error("limits", f"the legs' joint ranges (the URDF's, with this file's overrides) are not mirror "
                         f"images (by {asymmetry:.3g} rad); the gait swaps the legs every step: give both legs' "
                         "joints mirrored ranges")
    return actuators


def default_drivers(largest_current: float) -> dict:
    """The bridge's numbers a robot file may leave out (``largest_current``: the largest joint current limit, A):
    the exoskeleton's (atalante.yaml's ``drivers``) -- its joint-side encoders' counts per revolution, its 1 kHz
    period and both watchdogs -- and its current ramp scaled to the robot's drives: from zero to the largest
    current limit in as many ticks as the exoskeleton's rate limit takes to its own largest."""
    exoskeleton = load_parameters()
    bridge = exoskeleton["drivers"]
    ramp_ticks = max(joint["max_current"] for joint in exoskeleton["joints"].values()) / bridge["current_rate_limit"]
    return {**bridge, "current_rate_limit": largest_current / ramp_ticks}


def _per_joint(keys: Keys, transmission: dict, key: str, joints: tuple[str, ...]) -> dict:
    """URDF joint -> ``transmission[key]``: one positive number for every leg joint, or a mapping by URDF joint
    (the joints it leaves out keep their default); {} when the key is absent."""
    where, value = f"transmission.{key}", transmission.get(key)
    if value is None:
        return {}
    if isinstance(value, dict):
        given = keys.mapping(where, value, joints)
        return {joint: keys.number(f"{where}.{joint}", number, positive=True) for joint, number in given.items()}
    return dict.fromkeys(joints, keys.number(where, value, positive=True))


def _drivers(keys: Keys, transmission: dict, actuators: dict) -> dict:
    """The bridge's numbers (:func:`default_drivers`, the encoders' counts and the current ramp from
    ``transmission``); refused when a joint's range would overflow the protocol's 32-bit encoder counts."""
    drivers = default_drivers(max(spec["max_current"] for spec in actuators.values()))
    if "current_rate_limit" in transmission:
        drivers["current_rate_limit"] = keys.number("transmission.current_rate_limit",
                                                    transmission["current_rate_limit"], positive=True)
    counts = keys.counts("transmission.encoder_counts_per_rev",
                         transmission.get("encoder_counts_per_rev", drivers["encoder_counts_per_rev"]))
    widest = max(abs(angle) for spec in actuators.values() for angle in spec["position"])
    if widest * counts / (2.0 * np.pi) > INT32_MAX:
        raise keys.error("transmission.encoder_counts_per_rev", f"{counts} counts a revolution overflow the "
                         f"protocol's 32-bit encoder counts at {widest:g} rad (a joint's range)")
    drivers["encoder_counts_per_rev"] = counts
    return drivers


def _standing(keys: Keys, value, joint_types) -> dict:
    """The sagittal standing posture (hip, knee, ankle), of the joints the legs have."""
    present = tuple(key for key in DEFAULT_STANDING if key in joint_types)
    value = keys.mapping("standing", value, present)
    return {key: keys.number(f"standing.{key}", value.get(key, DEFAULT_STANDING[key])) for key in present}


def default_bounds(lengths: dict, sole: dict) -> dict:
    """The NLP bounds a robot file may leave out: the packaged exoskeleton's, scaled by the leg's length L
    (0.83 m for the exoskeleton) -- steps of 0.06-0.42 L at 0.05-0.4 m/s x L / 0.83, 0.5-1.2 s, 4.8 % of L of
    clearance -- and the feet at least 1.75 hip half-widths apart (and a sole's width plus 1 cm)."""
    leg = lengths["thigh"] + lengths["shank"]
    scale = leg / 0.83
    hip_to_sole = lengths["hip_below_base"] + lengths["ankle_height"]
    return {"step_time": [0.5, 1.2], "speed": [0.05 * scale, 0.4 * scale], "step_length": [0.06 * leg, 0.42 * leg],
            "default_step_length": 0.24 * leg, "default_step_duration": 0.8, "swing_clearance": 0.048 * leg,
            "min_foot_separation": max(1.75 * lengths["hip_half_width"], sole["width"] + 0.01),
            "base_height": [hip_to_sole + 0.7 * leg, hip_to_sole + leg + 0.02],
            "base_tilt": 0.1, "min_impact_speed": 0.05, "cop_margin": 0.8, "torsion_coefficient": 0.05,
            "min_normal_force_fraction": 0.1, "output_constraint": "dynamics", "torque_reference": 50.0,
            "max_impact_speed": 1e3, "max_landing_slide": 1e3, "min_lift_off_speed": 0.0, "swing_arc": 0.0}




# ---------------------------------------------------------------------- the model against Pinocchio
def check_dynamics(robot_file: FlatFootRobotFile, model_file) -> dict:
    """The largest mass-matrix and bias differences between the CasADi model built from ``model_file`` and
    Pinocchio on the ORIGINAL URDF (its root on the six base joints, the same joints locked), at random states;
    RobotFileError when they are not equal to rounding (a URDF feature the body tree missed)."""
    return checked_dynamics(robot_file, measure_dynamics(robot_file, model_file), "model")


def measure_dynamics(robot_file: FlatFootRobotFile, model_file, count: int = 6, seed: int = 0) -> dict:
    """``{mass_matrix, bias, scale}``: the largest differences (and entries) over ``count`` random states."""
    model = flat_foot_model(str(model_file))
    symbolic = AtalanteSymbolic(model)
    source = robot_file.parameters["robot_file"]
    armature = {source["joints"][actuator.joint]: actuator.armature for actuator in model.actuators}
    reference = floating_model(robot_file.urdf_path, locked=source["locked"], gravity=model.gravity,
                               armature=armature)
    data = reference.createData()
    order = [reference.joints[reference.getJointId(_urdf_joint(source, name))].idx_v for name in model.coordinates]
    rng = np.random.default_rng(seed)
    worst = {"mass_matrix": 0.0, "bias": 0.0, "scale": 0.0}
    for _ in range(count):
        q = np.concatenate([rng.uniform(-0.5, 0.5, 3), rng.uniform(-0.3, 0.3, 3), rng.uniform(-0.5, 0.5, model.nq - 6)])
        dq = rng.uniform(-2.0, 2.0, model.nq)
        q_pin, dq_pin = np.zeros(model.nq), np.zeros(model.nq)
        q_pin[order], dq_pin[order] = q, dq
        mass = pin.crba(reference, data, q_pin)
        mass = np.triu(mass) + np.triu(mass, 1).T
        bias = pin.rnea(reference, data, q_pin, dq_pin, np.zeros(model.nq))
        mass_ours = np.array(symbolic.mass_matrix(q))
        bias_ours = np.array(symbolic.bias(q, dq)).ravel()
        worst["mass_matrix"] = max(worst["mass_matrix"], float(np.abs(mass[np.ix_(order, order)] - mass_ours).max()))
        worst["bias"] = max(worst["bias"], float(np.abs(bias[order] - bias_ours).max()))
        worst["scale"] = max(worst["scale"], float(np.abs(mass).max()), float(np.abs(bias).max()))
    return worst


def _urdf_joint(source: dict, coordinate: str) -> str:
    return source["joints"].get(coordinate, coordinate)


def verify_gait(robot_file: FlatFootRobotFile, gait) -> dict:
    """Pinocchio's figures of ``gait`` on the robot file's ORIGINAL URDF (:func:`hzd_core.flat_foot.urdf_check.
    verify_flat_foot_gait`): the file's joint map, locked joints, sole frames and centre, and the armature its
    transmission adds."""
    parameters = robot_file.parameters
    source = parameters["robot_file"]
    forward = parameters["geometry"]["sole"]["centre_forward"] - robot_file.urdf.sole_origin[0]
    armature = {source["joints"][joint]: actuator(joint, spec).armature
                for joint, spec in parameters["actuators"].items()}
    soles = {f"{leg}_sole": (frame, (forward, 0.0, 0.0)) for leg, frame in source["sole_frames"].items()}
    return verify_flat_foot_gait(gait, robot_file.urdf_path, joints=source["joints"], locked=source["locked"],
                                 soles=soles, gravity=parameters["gravity"], armature=armature)
