"""Your 3D biped on flat feet from its own URDF: a robot file over a URDF that this test writes into a temporary
folder (tests/flat_foot_biped.py: no packaged robot; hip joints frontal, sagittal, transverse along the leg; a chest
on a waist joint the robot file leaves out; products of inertia; the sole a fixed link under and ahead of the
ankle), loaded, planned cold, verified by Pinocchio on that URDF and walked in MuJoCo; bad robot files and URDFs
refused in one line that names the file and the key or the joint, also under fuzzing."""

from datetime import timedelta

import numpy as np
import pytest
from flat_foot_biped import (
    CHEST_COM,
    EFFORTS,
    NAME,
    PELVIS_COM,
    ROLES,
    SHAPE,
    SOLE_AHEAD,
    WAIST_HEIGHT,
    biped_urdf,
    robot_file_data,
    write_biped,
)
from flat_foot_checks import assert_cold_gait_verified_on_urdf, assert_walks_twenty_steps
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hzd_core import robots
from hzd_core.atalante.model import load_parameters
from hzd_core.flat_foot.robot import flat_foot_model
from hzd_core.models.robot_file_common import RobotFileError
from hzd_core.models.robot_files import load_robot_file
from hzd_core.planning import PlanRequest, plan_gait

# Two robots: the default (37.6 kg, 0.32 m segments, the chest locked at the URDF's zero) and a heavier one
# (43 kg, a 0.35 m thigh over a 0.33 m shank, the chest locked 0.1 rad about the waist by the robot file's
# ``locked``).
BIPEDS = {
    "default": (NAME, {}, None),
    "heavier": (f"{NAME}_heavy", {"pelvis_mass": 10.0, "torso_mass": 15.0, "thigh_mass": 4.0, "shank_mass": 2.4,
                                  "thigh_length": 0.35, "shank_length": 0.33}, 0.1),
}


@pytest.fixture(scope="module", params=list(BIPEDS))
def biped(request, tmp_path_factory):
    name, shape, waist = BIPEDS[request.param]
    folder = tmp_path_factory.mktemp(request.param)
    loaded = load_robot_file(write_biped(folder, robot_file_data(name, waist=waist), **shape),
                             directory=folder / "derived")
    yield loaded, {**SHAPE, **shape}, waist
    robots.unregister(name)


@pytest.fixture(scope="module")
def torque_gait(biped):
    loaded, _, _ = biped
    result = plan_gait(PlanRequest(robot=loaded.robot.name, w1=1.0, w2=0.0))
    assert result.success, result.message
    return result.gait


def test_the_model_is_the_urdfs_legs_with_the_chest_locked_into_the_base(biped):
    loaded, shape, waist = biped
    parameters = loaded.source.parameters
    model = flat_foot_model(str(loaded.robot.model_file))
    assert parameters["robot_file"]["locked"] == {"waist_yaw": waist or 0.0} and model.nq == 18
    leg = sum(shape[f"{link}_mass"] for link in ("hip_link", "hip_link", "thigh", "shank", "ankle_link", "foot"))
    base = shape["pelvis_mass"] + shape["torso_mass"]
    assert model.total_mass == pytest.approx(base + 2 * leg, abs=1e-12)
    # the chest merged into the base, its COM turned about the waist by the lock angle
    angle, (x, y, z) = waist or 0.0, CHEST_COM
    chest = np.array([x * np.cos(angle) - y * np.sin(angle), x * np.sin(angle) + y * np.cos(angle), z + WAIST_HEIGHT])
    pelvis = next(body for body in parameters["bodies"] if body["name"] == "pelvis")
    assert pelvis["mass"] == pytest.approx(base)
    com = (shape["torso_mass"] * chest + shape["pelvis_mass"] * np.array(PELVIS_COM)) / base
    np.testing.assert_allclose(pelvis["com"], com, atol=1e-12)
    # the hip's joints in this URDF's order along the leg, each mapped to its own joint name
    assert model.actuated[:3] == ("right_hip_frontal", "right_hip_sagittal", "right_hip_transverse")
    assert parameters["robot_file"]["joints"]["left_hip_frontal"] == "l_hip_roll"
    assert parameters["segment_lengths"] == pytest.approx(
        {"thigh": shape["thigh_length"], "shank": shape["shank_length"], "ankle_height": shape["ankle_height"],
         "hip_below_base": shape["hip_drop"]}, abs=1e-12)
    # the left leg's COMs and y-products of inertia are the right's mirrored: no asymmetry at all
    asymmetry = parameters["mirror_asymmetry"]
    assert max(asymmetry[key] for key in ("mass", "com", "inertia", "origin", "limits")) < 1e-12
    assert model.actuator_array("armature") == pytest.approx(np.full(12, 100.0 ** 2 * 1.0e-5))
    assert parameters["geometry"]["sole"]["centre_forward"] == pytest.approx(SOLE_AHEAD)   # no sole.forward


def test_the_model_is_pinocchios_dynamics_on_the_original_urdf(biped):
    dynamics = biped[0].dynamics
    assert dynamics["scale"] > 10.0
    assert max(dynamics["mass_matrix"], dynamics["bias"]) < 1e-9 * dynamics["scale"]


def test_a_cold_solve_plans_a_gait_that_pinocchio_verifies_on_the_original_urdf(biped, torque_gait):
    loaded, _, _ = biped
    assert_cold_gait_verified_on_urdf(loaded, torque_gait)


def test_the_gait_walks_twenty_steps_in_mujoco(biped, torque_gait):
    # The robot file's gains, kp 1000, kd 50, blend 0.1, measured (20 steps, every other setting kept): the
    # default robot walked from kp 500 / kd 30 to kp 4000 / kd 120, fell at kp 1000 / kd 30, at kp 5000 / kd 150
    # and, at kp 3000 / kd 100, with the stack's 0.25 blend; the heavier one walked at kp 700-1500 / kd 40-60.
    # Without the transmission's rotor inertia the default robot's torque-only solve did not converge in 500
    # iterations.
    assert_walks_twenty_steps(torque_gait)


# ---------------------------------------------------------------------- the drives (the exoskeleton's protocol)
def test_the_drives_default_to_the_joint_torque_as_current_on_the_exoskeletons_bridge(biped):
    loaded, _, _ = biped
    assert (loaded.robot.hardware, loaded.robot.protocol) == ("atalante_udp", "atalante")
    model = flat_foot_model(str(loaded.robot.model_file))
    torque = model.actuator_array("torque")
    assert torque == pytest.approx([EFFORTS[ROLES[name.split("_", 1)[1]]] for name in model.actuated])   # the URDF's
    assert model.actuator_array("torque_per_amp") == pytest.approx(np.ones(12))       # 1 N m per A
    assert model.actuator_array("max_current") == pytest.approx(torque)               # at the torque limit
    assert model.actuator_array("torque_constant") == pytest.approx(np.full(12, 1.0 / 100.0))    # through the gear
    exoskeleton = load_parameters()["drivers"]
    drivers = model.parameters["drivers"]
    assert drivers["encoder_counts_per_rev"] == exoskeleton["encoder_counts_per_rev"] == 2 ** 19
    assert drivers["command_watchdog"] == drivers["state_watchdog"] == exoskeleton["state_watchdog"] == 0.05
    # the exoskeleton's ramp, 2 A a tick to its largest limit of 18 A (9 ticks), to this robot's largest current
    assert drivers["current_rate_limit"] == pytest.approx(max(EFFORTS.values()) / 9.0)


def test_the_drives_numbers_come_from_the_transmission(tmp_path):
    data = robot_file_data(name="strider_drives")
    data["transmission"].update({"joint_torque_per_amp": {"r_knee_pitch": 16.0, "l_knee_pitch": 16.0},
                                 "max_current": 8.0, "encoder_counts_per_rev": 2 ** 17, "current_rate_limit": 0.5})
    loaded = load_robot_file(write_biped(tmp_path, data), directory=tmp_path / "derived")
    try:
        model = flat_foot_model(str(loaded.robot.model_file))
        per_amp = dict(zip(model.actuated, model.actuator_array("torque_per_amp"), strict=True))
        assert {joint: value for joint, value in per_amp.items() if value != 1.0} == {"right_knee": 16.0,
                                                                                     "left_knee": 16.0}
        assert model.actuator_array("max_current") == pytest.approx(np.full(12, 8.0))     # given: no default
        assert model.parameters["drivers"]["encoder_counts_per_rev"] == 2 ** 17
        assert model.parameters["drivers"]["current_rate_limit"] == 0.5
    finally:
        robots.unregister("strider_drives")


# ---------------------------------------------------------------------- refusals
def _without(path):
    def change(data):
        *parents, last = path.split(".")
        del _node(data, parents)[last]
    return change


def _setting(path, value):
    def change(data):
        *parents, last = path.split(".")
        _node(data, parents)[last] = value
    return change


def _swapped(leg, first, second):
    def change(data):
        roles = data["legs"][leg]
        roles[first], roles[second] = roles[second], roles[first]
    return change


def _node(data, parents):
    for parent in parents:
        if not isinstance(data.get(parent), dict):
            data[parent] = {}
        data = data[parent]
    return data


BAD_FILES = {
    "unknown key": (_setting("wheels", 2), {}, "unknown key 'wheels'"),
    "missing key": (_without("sole"), {}, "missing key 'sole'"),
    "missing leg": (_without("legs.left"), {}, "legs: missing leg 'left'"),
    "missing leg key": (_without("legs.left.knee"), {}, "legs.left: missing 'knee'"),
    "unknown leg key": (_setting("legs.right.toe", "r_sole"), {}, "legs.right.toe: unknown key"),
    "joint named twice": (_setting("legs.left.knee", "r_knee_pitch"), {},
                          "legs: joint 'r_knee_pitch' is named for two roles"),
    "no such joint": (_setting("legs.right.knee", "r_knee"), {}, "no joint 'r_knee'"),
    "rotated origin": (None, {"left": {"knee_rpy": "0.1 0 0"}}, "joint 'l_knee_pitch''s frame is rotated"),
    "roles swapped": (_swapped("right", "hip_frontal", "hip_sagittal"), {},
                      "hip_sagittal joint 'r_hip_roll' turns about \\+x"),
    "knee about x": (None, {"right": {"knee_axis": "1 0 0"}, "left": {"knee_axis": "1 0 0"}},
                     "knee joint 'r_knee_pitch' turns about \\+x"),
    "knee about -y": (None, {"right": {"knee_axis": "0 -1 0"}, "left": {"knee_axis": "0 -1 0"}},
                      "knee joint 'r_knee_pitch' turns about an axis other than"),
    "legs not mirrored": (None, {"left": {"thigh_mass": 3.9}},
                          "not the right leg's mirror image: mass differs by 0.0361 .* at the link joint 'l_hip_yaw' "
                          "moves"),
    "no such sole": (_setting("legs.left.sole_frame", "l_heel"), {}, "no frame 'l_heel' for the sole"),
    "sole on the shank": (_setting("legs.right.sole_frame", "r_lower_leg"), {},
                          "sole frame 'r_lower_leg' does not move with 'r_ankle_roll'"),
    "base not the root": (_setting("base_link", "chest"), {}, "base_link 'chest' is not the URDF's root link"),
    "no such locked joint": (_setting("locked", {"neck_pitch": 0.0}), {},
                             "locked joint 'neck_pitch' is not a joint of the URDF"),
    "locked out of range": (_setting("locked", {"waist_yaw": 1.5}), {},
                            "locked joint 'waist_yaw' at 1.5 is outside its range \\[-0.8, 0.8\\]"),
    "a leg joint locked": (_setting("locked", {"r_knee_pitch": 0.3}), {},
                           "joint 'r_knee_pitch' is both a leg joint and locked"),
    "not XML": (None, "<robot><link name='hips'>", "urdf strider.urdf: Pinocchio cannot read it"),
    "binary garbage": (None, "\x00\x01garbage\x7f", "urdf strider.urdf: Pinocchio cannot read it"),
    "no URDF file": (_setting("urdf", "missing.urdf"), {}, "urdf: 'missing.urdf': no such file"),
    "zero sole length": (_setting("sole.length", 0.0), {}, "sole.length: must be positive, got 0.0"),
    "negative sole length": (_setting("sole.length", -0.2), {}, "sole.length: must be positive, got -0.2"),
    "sole length a word": (_setting("sole.length", "long"), {}, "sole.length: expected a finite number"),
    "blend of a whole step": (_setting("controller.blend_fraction", 1.0), {}, "controller.blend_fraction: must be "
                              "below 1"),
    "a balance on flat soles": (_setting("controller.balance", {"placement_gain": 1.0}), {},
                                "controller.balance: only a point-foot robot balances"),
    "upper body locked askew": (_setting("locked", {"waist_yaw": 0.8}), {},
                                "the base .* is not its own mirror image: its COM is 0.0082 m to the side"),
    "one knee's range overridden": (_setting("limits", {"r_knee_pitch": {"position": [0.0, 2.5]}}), {},
                                    r"limits: the legs' joint ranges .* are not mirror images \(by 0.3 rad\)"),
    "default step outside its range": (_setting("optimization_bounds", {"step_length": [0.2, 0.25]}), {},
                                       "optimization_bounds.default_step_length: 0.1536 is outside its range"),
    "gravity too large for a float": (_setting("gravity", 10 ** 400), {}, "gravity: expected a finite number"),
    "a drive key of another protocol": (_setting("transmission.torque_constant", 0.1), {},
                                        "transmission.torque_constant: unknown key"),
    "no torque per ampere": (_setting("transmission.joint_torque_per_amp", 0.0), {},
                             "transmission.joint_torque_per_amp: must be positive, got 0.0"),
    "a current limit of no leg joint": (_setting("transmission.max_current", {"waist_yaw": 5.0}), {},
                                        "transmission.max_current.waist_yaw: unknown key"),
    "a current limit a word": (_setting("transmission.max_current", {"r_knee_pitch": "high"}), {},
                               "transmission.max_current.r_knee_pitch: expected a finite number"),
    "encoder counts not whole": (_setting("transmission.encoder_counts_per_rev", 4096.5), {},
                                 "transmission.encoder_counts_per_rev: expected a positive whole number of counts"),
    "encoder counts past 32 bits": (_setting("transmission.encoder_counts_per_rev", 2 ** 33), {},
                                    "transmission.encoder_counts_per_rev: 8589934592 counts a revolution overflow the "
                                    "protocol's 32-bit encoder counts at 2.2 rad"),
    "no current ramp": (_setting("transmission.current_rate_limit", -1.0), {},
                        "transmission.current_rate_limit: must be positive"),
}


@pytest.mark.parametrize("case", BAD_FILES)
def test_a_bad_robot_file_or_urdf_is_refused_in_one_line_and_registers_nothing(case, tmp_path):
    change, urdf, message = BAD_FILES[case]
    data = robot_file_data(name="strider_bad")
    if change is not None:
        change(data)
    urdf_text = urdf if isinstance(urdf, str) else biped_urdf(**urdf)
    path = write_biped(tmp_path, data, urdf_text)
    with pytest.raises(RobotFileError, match=message) as error:
        load_robot_file(path, directory=tmp_path / "derived")
    assert "\n" not in str(error.value) and str(path) in str(error.value)
    assert not robots.is_known("strider_bad") and not (tmp_path / "derived").exists()


# ---------------------------------------------------------------------- fuzzing
FUZZED_PATHS = ("name", "label", "family", "urdf", "base_link", "legs", "legs.right", "legs.right.knee",
                "legs.left.hip_transverse", "legs.left.sole_frame", "sole", "sole.length", "sole.width",
                "sole.forward", "sole.thickness", "locked", "locked.waist_yaw", "transmission.gear_ratio",
                "transmission.rotor_inertia", "transmission.joint_torque_per_amp", "transmission.max_current",
                "transmission.encoder_counts_per_rev", "transmission.current_rate_limit", "controller.kp",
                "controller.blend_fraction", "standing.knee",
                "gravity", "friction_coefficient", "limits.r_knee_pitch.torque", "limits.l_hip_yaw.position",
                "optimization_bounds.step_time", "optimization_bounds.swing_clearance", "wheels")
NAMES = ("strider_fuzz", "", "atalante", "hips", "chest", "waist_yaw", "r_knee_pitch", "l_hip_roll", "r_sole",
         "strider.urdf", "../strider.urdf", "flat_foot_3d", "planar_point_foot")
# plausible numbers and the URDF's own names as often as wild values: a mutated file gets past the first checks
WILD_VALUES = st.one_of(
    st.floats(-2.0, 200.0), st.sampled_from(NAMES), st.none(), st.booleans(), st.integers(-10, 10),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=8), st.lists(st.floats(-2, 2), max_size=3),
    st.dictionaries(st.sampled_from(NAMES), st.floats(-1, 1), max_size=2))


@settings(max_examples=50, deadline=timedelta(seconds=20),
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(mutations=st.lists(st.tuples(st.sampled_from(FUZZED_PATHS), WILD_VALUES), min_size=1, max_size=3))
def test_a_mutated_robot_file_loads_or_is_refused_in_one_line(mutations, tmp_path):
    """The deadline only bounds a hang (a load takes a fraction of a second)."""
    data = robot_file_data(name="strider_fuzz")
    for key, value in mutations:
        _setting(key, value)(data)
    path = write_biped(tmp_path, data)
    try:
        loaded = load_robot_file(path, directory=tmp_path / "derived")
    except RobotFileError as error:
        assert "\n" not in str(error) and str(path) in str(error), str(error)
        return
    assert robots.robot(loaded.robot.name) is loaded.robot
    robots.unregister(loaded.robot.name)
