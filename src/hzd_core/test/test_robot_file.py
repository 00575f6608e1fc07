"""Your planar biped from its own URDF: a robot file over a URDF that this test writes into a temporary folder
(no packaged robot: other masses, lengths and COM offsets, its own joint names, hips below and ahead of the
base frame, a left leg whose frame is turned half a turn, knees about -y, a toe mass lumped into the shin),
loaded, checked against Pinocchio on that URDF, planned, and walked in MuJoCo; the packaged robots' generated
URDFs read back to their parameter files; bad files refused in one line."""

import hashlib
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
import yaml
from walker_robot import (
    HIP,
    LEFT_KNEE,
    NAME,
    RIGHT_KNEE,
    SHIN,
    THIGH,
    TOE_MASS,
    TORSO,
    inertial,
    robot_file_data,
    walker_urdf,
    write_robot,
)

from amber_driver.hardware import AmberUdpHardware
from hzd_core import robots
from hzd_core.control.config import controller_model
from hzd_core.evaluation.closed_loop import evaluate_gait
from hzd_core.evaluation.engines import make_engine
from hzd_core.gait import Gait
from hzd_core.models import MODEL_FILES, model_digest
from hzd_core.models.robot_file_common import RobotFileError, check_planned_on, write_model_file
from hzd_core.models.robot_files import load_robot_file
from hzd_core.planar.model import amber_model, amber_urdf, load_parameters
from hzd_core.planar.robot_file import BOARD_KEYS, default_board, measure_dynamics, read_robot_file
from hzd_core.planning import PlanRequest, plan_gait
from hzd_core.trajopt.solve import CONVERGED_STATUSES

try:
    from hzd_planner import cli
except ImportError:   # the planner package is a sibling source folder
    sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "hzd_planner"))
    from hzd_planner import cli

@pytest.fixture(scope="module")
def loaded(tmp_path_factory):
    folder = tmp_path_factory.mktemp("your_robot")
    loaded = load_robot_file(write_robot(folder), directory=folder / "derived")
    yield loaded
    robots.unregister(NAME)


@pytest.fixture(scope="module")
def gait(loaded):
    result = plan_gait(PlanRequest(robot=NAME, w1=1.0, w2=1.0))
    assert result.success, result.message
    return result.gait


def test_the_parameters_are_the_urdfs_links(loaded):
    p = loaded.source.parameters
    assert robots.robot(NAME) is loaded.robot and loaded.robot.planar
    shin_mass = SHIN["mass"] + TOE_MASS
    shin_com = (SHIN["mass"] * -SHIN["com"][2] + TOE_MASS * SHIN["length"]) / shin_mass
    shin_inertia = (SHIN["inertia"][1] + SHIN["mass"] * (shin_com + SHIN["com"][2]) ** 2
                    + TOE_MASS * (SHIN["length"] - shin_com) ** 2 + 1e-5)
    expected = {"torso": {"mass": 8.0, "com_above_hip": TORSO["com"][2] - HIP[1], "inertia_yy": 0.25},
                "thigh": {"mass": 2.5, "length": 0.35, "com_below_hip": 0.13, "inertia_yy": 0.04},
                "shin": {"mass": shin_mass, "length": 0.38, "com_below_knee": shin_com, "inertia_yy": shin_inertia}}
    for link, numbers in expected.items():
        assert p[link] == pytest.approx(numbers, rel=1e-12, abs=1e-12), link
    # the left leg is turned half a turn and the knees turn about -y: the signs bring them to the model's
    joints = p["robot_file"]["joints"]
    assert {name: (entry["joint"], entry["sign"]) for name, entry in joints.items()} == {
        "q_hipR": ("r_hip", 1), "q_kneeR": ("r_knee", -1), "q_hipL": ("l_hip", -1), "q_kneeL": ("l_knee", 1)}
    assert p["limits"]["position"] == {"q_hipR": [-1.5, 1.5], "q_kneeR": [0.0, 1.5], "q_hipL": [-1.5, 1.5],
                                       "q_kneeL": [0.0, 1.5]}
    assert (p["limits"]["torque"], p["limits"]["velocity"]) == (100.0, 9.0)   # the smallest of the URDF's
    assert amber_model(str(loaded.robot.model_file)).armature_value == pytest.approx(30.0 ** 2 * 2.0e-4)


def test_the_model_is_pinocchios_dynamics_on_the_original_urdf(loaded):
    """The loader's own measurement (M and h through the exact coordinate map), and an independent one written
    here: feet, COM, kinetic and potential energy of Pinocchio's model of the URDF on a planar root joint."""
    dynamics = loaded.dynamics
    assert max(dynamics["mass_matrix"], dynamics["bias"]) < 1e-12 * dynamics["scale"]
    model = amber_model(str(loaded.robot.model_file))
    pin_model = pin.buildModelFromXML(walker_urdf(), pin.JointModelComposite()
                                      .addJoint(pin.JointModelPX()).addJoint(pin.JointModelPZ())
                                      .addJoint(pin.JointModelRY()))
    armature = np.zeros(pin_model.nv)
    armature[3:] = model.armature_value
    pin_model.armature = armature
    data = pin_model.createData()
    rng = np.random.default_rng(5)
    for _ in range(5):
        q, dq = np.r_[rng.uniform(-0.5, 0.5, 3), rng.uniform(-1, 1, 4)], rng.uniform(-2, 2, 7)
        qp = _to_pinocchio(pin_model, q)
        pin.framesForwardKinematics(pin_model, data, qp)
        for frame, foot in (("r_toe", model.stance_foot), ("l_toe", model.swing_foot)):
            position = data.oMf[pin_model.getFrameId(frame)].translation[[0, 2]]
            np.testing.assert_allclose(np.array(foot(q)).ravel(), position, atol=1e-12)
        np.testing.assert_allclose(np.array(model.center_of_mass(q)).ravel(),
                                   pin.centerOfMass(pin_model, data, qp)[[0, 2]], atol=1e-12)
        step = 1e-6
        velocity = (_to_pinocchio(pin_model, q + step * dq) - _to_pinocchio(pin_model, q - step * dq)) / (2 * step)
        kinetic = 0.5 * velocity @ _symmetric(pin.crba(pin_model, data, qp)) @ velocity
        assert 0.5 * dq @ np.array(model.mass_matrix(q)) @ dq == pytest.approx(kinetic, rel=1e-8)
        gravity = np.array([(_potential(pin_model, data, q + step * e) - _potential(pin_model, data, q - step * e))
                            / (2 * step) for e in np.eye(7)])
        np.testing.assert_allclose(np.array(model.bias(q, np.zeros(7))).ravel(), gravity, atol=1e-6)


def _to_pinocchio(pin_model, q):
    """The URDF's configuration of the model's q, written here from the URDF's layout: the base origin is the
    hip minus the turned hip offset; the right knee and the left hip turn about -y of the base."""
    x, z, pitch, hip_r, knee_r, hip_l, knee_l = q
    c, s = np.cos(pitch), np.sin(pitch)
    base = [x - (c * HIP[0] + s * HIP[1]), z - (-s * HIP[0] + c * HIP[1]), pitch]
    joints = {"r_hip": hip_r, "r_knee": -knee_r, "l_hip": -hip_l, "l_knee": knee_l}
    qp = np.zeros(pin_model.nq)
    qp[:3] = base
    for name, angle in joints.items():
        qp[pin_model.joints[pin_model.getJointId(name)].idx_q] = angle
    return qp


def _symmetric(upper):
    return np.triu(upper) + np.triu(upper, 1).T


def _potential(pin_model, data, q):
    return pin.computePotentialEnergy(pin_model, data, _to_pinocchio(pin_model, q))


def test_the_gait_records_the_robot_file_and_the_urdf_by_content(loaded, gait):
    source = loaded.source
    assert gait.robot == NAME and gait.metrics["status"] in CONVERGED_STATUSES
    assert gait.metrics["robot_file"] == {
        "file": str(source.path), "sha256": hashlib.sha256(source.path.read_bytes()).hexdigest(),
        "urdf": str(source.urdf_path), "urdf_sha256": hashlib.sha256(source.urdf_path.read_bytes()).hexdigest()}
    # the planning model's hash, which the controller checks, is the derived parameter file's: it names both files
    assert gait.planned_model_digest() == model_digest(loaded.robot.model_file)
    assert load_parameters(gait.model_file)["robot_file"]["urdf_sha256"] == gait.metrics["robot_file"]["urdf_sha256"]
    assert abs(gait.metrics["max_torque"]) <= 100.0 + 1e-6 and gait.metrics["periodicity_error"] < 1e-6


def test_a_robot_facing_minus_x_of_its_base_is_the_same_robot(loaded, tmp_path):
    data = {**robot_file_data(name="tmpwalker_turned"), "frame": {"forward": "-x", "up": "+z"}}
    turned = read_robot_file(write_robot(tmp_path, data, walker_urdf(turned=True))).parameters
    for key in ("torso", "thigh", "shin", "transmission"):
        assert turned[key] == pytest.approx(loaded.source.parameters[key], rel=1e-12, abs=1e-12), key
    assert turned["limits"] == loaded.source.parameters["limits"]
    assert turned["robot_file"]["joints"] == loaded.source.parameters["robot_file"]["joints"]


def test_a_gait_of_one_urdf_is_refused_by_a_controller_of_another(loaded, gait, tmp_path):
    """The controller's model check (the planning model's content hash) sees an edited URDF."""
    assert controller_model(gait)[1] == loaded.robot.model_file                   # its own model: accepted
    heavier = walker_urdf().replace('<mass value="8.0"/>', '<mass value="9.0"/>')
    other = read_robot_file(write_robot(tmp_path, robot_file_data(), heavier))
    assert other.parameters["torso"]["mass"] == 9.0 and other.urdf_sha256 != loaded.source.urdf_sha256
    with pytest.raises(ValueError, match="planned on another robot model"):
        controller_model(gait, write_model_file(other, tmp_path / "derived"))


def test_a_gait_is_refused_by_a_robot_file_it_was_not_planned_on(loaded, gait, tmp_path):
    """What controller_node -p robot_file:= checks first: the gait's robot, and the SHA-256 of both files."""
    check_planned_on(loaded.source, gait)                                        # as planned: accepted
    relabelled = {**robot_file_data(), "label": "the same walker, renamed"}
    heavier = walker_urdf().replace('<mass value="8.0"/>', '<mass value="8.2"/>')
    cases = {"label": (relabelled, None, "the robot file: .* is not the one the gait was planned on"),
             "urdf": (robot_file_data(), heavier, "urdf: .*walker.urdf .* is not the one the gait was planned on"),
             "other": (robot_file_data(name="tmpwalker_other"), None, "name: the gait is for robot 'tmpwalker'")}
    for folder, (data, urdf_text, message) in cases.items():
        robot_file = read_robot_file(write_robot(tmp_path / folder, data, urdf_text))
        with pytest.raises(RobotFileError, match=message) as error:
            check_planned_on(robot_file, gait)
        assert "\n" not in str(error.value) and str(robot_file.path) in str(error.value)


def test_its_motor_board_is_amber_udp_from_the_derived_parameter_file(loaded):
    """The loader gives a planar robot AMBER-3M's board protocol; the driver reads the robot's numbers (four
    joints, the URDF's smallest effort as the torque limit, the default board's encoders)."""
    assert loaded.robot.hardware == "amber_udp"
    hardware = AmberUdpHardware(model_file=loaded.robot.model_file)
    assert hardware.joint_names == ["q_hipR", "q_kneeR", "q_hipL", "q_kneeL"]
    transmission = hardware.transmission
    assert transmission.torque_clamp == pytest.approx(100.0) and transmission.gear_ratio == 30.0
    assert transmission.joint_counts_per_radian == pytest.approx(8192 * 30.0 / (2 * np.pi))
    hardware.close()


def test_it_walks_in_mujoco_with_the_closed_loop(loaded, gait):
    engine = make_engine("mujoco", gait, "flat")
    assert float(np.sum(engine.sim.model.body_mass)) == pytest.approx(8.0 + 2 * (2.5 + 1.2 + TOE_MASS))
    assert robots.robot(NAME).evaluation_defaults(gait) == {"kp": 200.0, "kd": 20.0}     # the robot file's gains
    result = evaluate_gait(gait, terrain="flat", steps=12, engine="mujoco")
    assert result.walked, result.failure
    assert result.steps == 12


def test_hzd_evaluate_walks_its_gait_in_a_new_process_given_the_robot_file(loaded, gait, tmp_path):
    """A saved gait of a robot file's robot is evaluated in a process that has not loaded the robot file: with
    ``--robot-file`` it walks; without, one line says which robot is unknown (exit 2)."""
    gait_file = gait.save(tmp_path / "gait.yaml")
    environment = {**os.environ, "HZD_CACHE_DIR": str(tmp_path / "cache")}
    command = [sys.executable, "-m", "hzd_planner.evaluate_cli", "run", str(gait_file), "--steps", "4"]
    walked = subprocess.run([*command, "--robot-file", str(loaded.source.path)], capture_output=True, text=True,
                            env=environment, timeout=300)
    assert walked.returncode == 0 and "| walked | steps 4 |" in walked.stdout, walked.stdout + walked.stderr
    unknown = subprocess.run(command, capture_output=True, text=True, env=environment, timeout=300)
    assert unknown.returncode == 2 and NAME in unknown.stderr, unknown.stdout + unknown.stderr
    assert "Traceback" not in unknown.stderr and len(unknown.stderr.strip().splitlines()) == 1, unknown.stderr


def test_hzd_evaluate_gap_takes_the_robot_file_too(loaded, gait, tmp_path):
    """The reality gap's single runs (``--mismatch``) of a robot file's gait, in a new process given the file."""
    gait_file = gait.save(tmp_path / "gait.yaml")
    environment = {**os.environ, "HZD_CACHE_DIR": str(tmp_path / "cache")}
    command = [sys.executable, "-m", "hzd_planner.evaluate_cli", "gap", str(gait_file), "--mismatch",
               "inertial=0.05", "--steps", "3", "--robot-file", str(loaded.source.path)]
    run = subprocess.run(command, capture_output=True, text=True, env=environment, timeout=300)
    assert run.returncode == 0, run.stdout + run.stderr
    summary = json.loads(run.stdout.strip().splitlines()[-1])
    assert summary["mismatch"] == "inertial=0.05" and summary["walked"] and summary["steps"] == 3


def test_hzd_plan_robot_file_plans_it_cold_with_progress(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("HZD_CACHE_DIR", str(tmp_path / "cache"))
    path = write_robot(tmp_path / "robot", robot_file_data(name="tmpwalker_cli"))
    output = tmp_path / "gait.yaml"
    try:
        assert cli.main(["--robot-file", str(path), "-o", str(output)]) == 0
    finally:
        robots.unregister("tmpwalker_cli")
    captured = capsys.readouterr()
    assert "iter" in captured.err and "against Pinocchio" in captured.err
    assert "torque-only gait" in captured.out                     # no gait library: the continuation, cold
    gait = Gait.load(output)
    assert gait.robot == "tmpwalker_cli" and gait.metrics["robot_file"]["file"] == str(path)


def packaged_robot_file(robot, folder, **keys) -> Path:
    """A robot file over the URDF that amber_urdf writes from a packaged robot's parameter file."""
    parameters = load_parameters(MODEL_FILES[robot])
    data = {**robot_file_data(name=f"{robot}_from_urdf"), "base_link": "torso",
            "legs": {"right": {"hip": "q_hipR", "knee": "q_kneeR", "foot": "right_foot"},
                     "left": {"hip": "q_hipL", "knee": "q_kneeL", "foot": "left_foot"}},
            "transmission": {key: value for key, value in parameters["transmission"].items()
                             if key in ("gear_ratio", "rotor_inertia", *BOARD_KEYS)}, **keys}
    return write_robot(folder, data, amber_urdf(parameters))


@pytest.mark.parametrize("robot", ["amber3m", "rabbit"])
def test_a_packaged_robots_generated_urdf_reads_back_to_its_parameter_file(robot, tmp_path):
    """amber_urdf writes the URDF from the parameter file; a robot file over it derives the same numbers."""
    parameters = load_parameters(MODEL_FILES[robot])
    data = yaml.safe_load(packaged_robot_file(robot, tmp_path).read_text())
    derived = read_robot_file(tmp_path / "walker.robot.yaml").parameters
    for link in ("torso", "thigh", "shin"):
        dynamic = {key: value for key, value in parameters[link].items() if key != "length" or link != "torso"}
        assert derived[link] == pytest.approx(dynamic, rel=1e-12, abs=1e-12), link      # torso length: drawing only
    for key in ("coordinates", "actuated", "gravity", "limits", "contact"):
        assert derived[key] == parameters[key], key
    # AMBER-3M's motor-board numbers come through the robot file; RABBIT, which gives none, gets the default board
    assert derived["transmission"] == {**default_board(parameters["limits"]["torque"]), **data["transmission"]}


@pytest.mark.parametrize("robot", ["amber3m", "rabbit"])
def test_a_packaged_robot_through_its_urdf_plans_the_packaged_gait(robot, tmp_path, monkeypatch):
    """With its parameter file's bounds, initial guess and safety ranges, the robot file's robot is the packaged
    robot: both plan cold (no gait library) to the same gait."""
    monkeypatch.setenv("HZD_AMBER_LIBRARY", "off")
    parameters = load_parameters(MODEL_FILES[robot])
    keys = {key: parameters[key] for key in ("optimization_bounds", "reference_gait", "safety", "num_nodes")
            if key in parameters}
    loaded = load_robot_file(packaged_robot_file(robot, tmp_path, **keys), directory=tmp_path / "derived")
    try:
        packaged, ours = (plan_gait(PlanRequest(robot=name, w1=1.0, w2=1.0)) for name in (robot, loaded.robot.name))
    finally:
        robots.unregister(loaded.robot.name)
    assert packaged.success and ours.success, (packaged.message, ours.message)
    assert ours.metrics["torque_cost"] == pytest.approx(packaged.metrics["torque_cost"], rel=1e-9)
    assert ours.metrics["saltation_norm"] == pytest.approx(packaged.metrics["saltation_norm"], rel=1e-9)
    for key in ("q", "dq", "u"):
        np.testing.assert_allclose(ours.gait.trajectory[key], packaged.gait.trajectory[key], atol=1e-9, rtol=0)


def _without(key):
    def change(data):
        del data[key]
    return change


def _setting(path, value):
    def change(data):
        *parents, last = path.split(".")
        node = data
        for parent in parents:
            node = node[parent]
        node[last] = value
    return change


ARM = (f'<link name="arm">{inertial(1.0, (0, 0, 0), (0.01, 0.01, 0.01))}</link><joint name="shoulder" '
       'type="revolute"><parent link="body"/><child link="arm"/><axis xyz="0 1 0"/>'
       '<limit lower="-1" upper="1" effort="1" velocity="1"/></joint>')
BOOM = (f'<link name="boom">{inertial(1.5, (0, 0, 0), (0.01, 0.01, 0.01))}</link><joint name="boom_fixed" '
        'type="fixed"><parent link="boom"/><child link="body"/></joint>')
LOOP = '<joint name="loop" type="fixed"><parent link="r_toe"/><child link="body"/></joint>'
BAD_FILES = {
    "missing key": (_without("base_link"), None, "missing key 'base_link'"),
    "unknown key": (_setting("wheels", 2), None, "unknown key 'wheels'"),
    "wrong family": (_setting("family", "flat_foot"), None, "family: 'flat_foot' is not a family"),
    "packaged name": (_setting("name", "amber3m"), None, "name: 'amber3m' is a packaged robot's name"),
    "no such joint": (_setting("legs.right.knee", "r_kne"), None, "joint 'r_kne' is not a moving joint"),
    "no such foot": (_setting("legs.left.foot", "l_heel"), None, "foot frame 'l_heel' is not a link"),
    "foot on the thigh": (_setting("legs.left.foot", "l_thigh"), None, "moves with joint 'l_hip', not with knee"),
    "no such base": (_setting("base_link", "pelvis"), None, "base link 'pelvis' is not a link"),
    "no URDF": (_setting("urdf", "missing.urdf"), None, "urdf: 'missing.urdf': no such file"),
    "stance leg": (_setting("stance_leg", "middle"), None, "stance_leg: 'middle' is not one of"),
    "bad number": (_setting("transmission.gear_ratio", -3), None, "transmission.gear_ratio: must be positive"),
    "fractional counts": (_setting("transmission.encoder_counts_per_rev", 8192.5), None,
                          "transmission.encoder_counts_per_rev: expected a positive whole number"),
    "even nodes": (_setting("num_nodes", 24), None, "num_nodes: expected an odd whole number of collocation nodes"),
    "too many nodes": (_setting("num_nodes", 101), None, "num_nodes: expected an odd whole number .* in 5..61"),
    "fractional nodes": (_setting("num_nodes", 21.0), None, "num_nodes: expected an odd whole number"),
    "knee ranges differ": (_setting("limits", {"position": {"l_knee": [0.0, 1.2]}}), None, "ranges must be equal"),
    "non-planar axis": (None, walker_urdf(left_knee_axis="1 0 0"), "'l_knee' turns about .* not about the plane"),
    "not XML": (None, "<robot><link name='body'>", "the URDF does not parse as XML"),
    "no base link": (None, "<robot name='r'><link name='torso'/></robot>", "base link 'body' is not a link"),
    "not a URDF": (None, "<robot name='r'><link name='body'/><joint name='j' type='revolute'><parent link='body'/>"
                         "<child link='ghost'/></joint></robot>", "Pinocchio cannot build a model from the URDF"),
    "COM off the line": (None, walker_urdf(left_thigh={**THIGH, "com": (0.03, 0.0, -0.13)}), "forward of its link"),
    "legs differ": (None, walker_urdf(left_thigh={**THIGH, "mass": 2.6}), "the legs differ: thigh mass"),
    "knees bend forward": (None, walker_urdf(knees=(LEFT_KNEE, RIGHT_KNEE)), "optimization_bounds.knee: the knee's"),
    "mass above the base": (None, walker_urdf(extra=BOOM), "1.5 kg of the URDF's links lie outside 'body'"),
    "a loop of joints": (None, walker_urdf(extra=LOOP), "Pinocchio cannot build a model from the URDF"),
    "extra joint": (None, walker_urdf(extra=ARM), "joints \\['shoulder'\\] are not a leg's hip or knee"),
}


@pytest.mark.parametrize("case", BAD_FILES)
def test_a_bad_robot_file_is_refused_in_one_line_and_registers_nothing(case, tmp_path):
    change, urdf_text, message = BAD_FILES[case]
    data = robot_file_data(name="tmpwalker_bad")
    if change is not None:
        change(data)
    path = write_robot(tmp_path, data, urdf_text)
    with pytest.raises(RobotFileError, match=message) as error:
        load_robot_file(path, directory=tmp_path / "derived")
    assert "\n" not in str(error.value) and str(path) in str(error.value)
    assert not robots.is_known("tmpwalker_bad") and not (tmp_path / "derived").exists()


def test_hzd_plan_refuses_a_bad_robot_file_with_status_2(tmp_path, capsys):
    data = robot_file_data(name="tmpwalker_bad")
    del data["legs"]
    with pytest.raises(SystemExit) as exit_info:
        cli.main(["--robot-file", str(write_robot(tmp_path, data)), "-o", str(tmp_path / "gait.yaml")])
    assert exit_info.value.code == 2 and "missing key 'legs'" in capsys.readouterr().err
    assert not (tmp_path / "gait.yaml").exists()


def test_the_dynamics_measurement_sees_a_wrong_model(loaded, tmp_path):
    """The load-time check can fail: a parameter file with another torso mass is measured as different."""
    wrong = dict(loaded.source.parameters, torso={**loaded.source.parameters["torso"], "mass": 8.5})
    path = tmp_path / "wrong.yaml"
    path.write_text(yaml.safe_dump(wrong))
    difference = measure_dynamics(loaded.source, path)
    assert difference["mass_matrix"] > 0.1


def test_a_folder_that_cannot_be_written_is_one_line_too(tmp_path):
    blocker = tmp_path / "not_a_folder"
    blocker.write_text("a file where the derived parameter files would go")
    with pytest.raises(RobotFileError, match="cannot write its parameter file") as error:
        load_robot_file(write_robot(tmp_path / "robot", robot_file_data(name="tmpwalker_bad")), directory=blocker)
    assert "\n" not in str(error.value) and not robots.is_known("tmpwalker_bad")
