"""ODRI Bolt from the published bolt.urdf (example-robot-data), through a point-foot robot file: the model matches
Pinocchio on the original URDF, a cold solve plans the paper's cost with the contact a point (three rows, a force),
the gait's outputs pass through its nodes, Pinocchio verifies it on the original URDF, and the controller's
point-foot balance walks it in MuJoCo, where the outputs alone fall."""

import dataclasses
import math
import pickle

import numpy as np
import pinocchio as pin
import pytest
import yaml
from flat_foot_checks import PUBLISHED, assert_cold_gait_verified_on_urdf, planned_gait, published_robot

from hzd_core import robots
from hzd_core.control import ControllerConfig, GaitTracker, HzdController
from hzd_core.control.point_foot_balance import BalanceSettings, base_rotation
from hzd_core.evaluation.closed_loop import evaluate_gait
from hzd_core.flat_foot.gait import FlatFootGaitProblem
from hzd_core.flat_foot.robot import flat_foot_model
from hzd_core.flat_foot.robot_file import verify_gait
from hzd_core.gait_model_check import ALL_FIGURES, check_on_model
from hzd_core.hardware import RobotState
from hzd_core.models.robot_file_common import RobotFileError
from hzd_core.models.robot_files import load_robot_file
from hzd_core.native import NativeUnavailable
from hzd_core.native.controller import config_struct
from hzd_core.trajopt.assembly import COLLOCATION_GROUPS

ROBOT_FILE = PUBLISHED / "bolt.robot.yaml"
NAME = "bolt"
loaded = published_robot(ROBOT_FILE.name, NAME)
balanced_gait = planned_gait(NAME, 1.0, 1e-3)


def test_the_robot_is_the_urdfs_on_point_feet(loaded):
    parameters = loaded.source.parameters
    model = flat_foot_model(str(loaded.robot.model_file))
    assert loaded.robot.family == robots.POINT_FOOT_3D and model.foot == "point"
    assert model.nq == 12 and model.actuated == ("right_hip_frontal", "right_hip_sagittal", "right_knee",
                                                 "left_hip_frontal", "left_hip_sagittal", "left_knee")
    assert model.total_mass == pytest.approx(1.25387789, abs=1e-8)
    assert parameters["segment_lengths"] == pytest.approx(
        {"thigh": 0.2, "shank": 0.2, "ankle_height": 0.0, "hip_below_base": 0.0386})
    # the contact point sits 8 mm outside the knee's plane, mirrored on the left leg
    frames = {body.name: body.joint_origin for body in model.bodies if body.joint_type == "fixed"}
    assert frames["right_sole"] == pytest.approx((0.0, -0.008, -0.2)) and frames["left_sole"] == pytest.approx(
        (0.0, 0.008, -0.2))


def test_no_driver_is_named_for_a_point_foot_robot(loaded):
    """No hardware speaks to a point-foot robot: the descriptor names none (the controller node's factory then
    says that it is a simulation-only robot) rather than the exoskeleton's drives."""
    assert (loaded.robot.hardware, loaded.robot.protocol) == ("", "")


def test_the_model_is_pinocchios_on_the_original_urdf(loaded):
    dynamics = loaded.dynamics
    assert dynamics["scale"] > 1.0
    assert dynamics["mass_matrix"] < 1e-9 * dynamics["scale"] and dynamics["bias"] < 1e-9 * dynamics["scale"]


def test_a_cold_solve_plans_a_point_foot_gait_that_pinocchio_verifies(loaded, balanced_gait):
    figures = assert_cold_gait_verified_on_urdf(loaded, balanced_gait)
    assert figures["guard_flatness"] is None                  # a point lands at any angle
    assert balanced_gait.contact["type"] == "point_foot_3d"
    assert len(balanced_gait.trajectory["contact_force"][0]) == 3
    # the saltation term, balanced, cuts ||S_e||_2 from thousands (the torque-only orbit's) to tens
    assert 1.0 < balanced_gait.metrics["saltation_norm"] < 50.0


def test_the_joints_are_the_outputs_polynomial_and_the_stance_point_stays_put(loaded, balanced_gait):
    """Exact outputs on a point foot: the joints are the Bezier polynomial at every node, velocities too, and the
    stance point is held at every node; Pinocchio sees it not move."""
    assert balanced_gait.metrics["output_constraint"] == "exact"
    assert balanced_gait.metrics["output_error"] < 1e-9
    figures = {figure.name for figure in check_on_model(balanced_gait, complete=True)}
    assert figures == set(ALL_FIGURES) - {"output_dynamics", "collocation"}
    urdf = verify_gait(loaded.source, balanced_gait)
    assert urdf["stance_drift"] < 1e-9 and urdf["stance_velocity"] < 1e-9


def test_a_point_foot_collocates_the_base_rotation_alone(loaded):
    """With the joints the polynomial and the stance point held, only roll, pitch and yaw are integrated."""
    model = flat_foot_model(str(loaded.robot.model_file))
    exact = FlatFootGaitProblem(model, output_constraint="exact", with_saltation=False)
    position = FlatFootGaitProblem(model, output_constraint="position", with_saltation=False)
    intervals = exact.num_intervals
    for group in COLLOCATION_GROUPS:
        assert exact.constraints.indices(group).size == 3 * intervals
        assert position.constraints.indices(group).size == model.nq * intervals


@pytest.mark.parametrize(("edit", "message"), [
    (lambda data: data.update(sole={"length": 0.1, "width": 0.05}), "a point foot has no sole"),
    (lambda data: data["legs"]["right"].pop("knee"), "missing 'knee'"),
    (lambda data: data["legs"]["left"].pop("hip_frontal"), "the legs name different joints"),
    (lambda data: data["legs"]["right"].update(ankle_sagittal="FR_KFE"), "ankle_sagittal"),
    (lambda data: data["controller"]["balance"].update(gain=1.0), "controller.balance.gain: unknown key"),
    (lambda data: data["controller"]["balance"].update(placement_window=[0.7, 0.1]), "placement_window must be"),
    (lambda data: data["controller"]["balance"].update(placement_gain=-1.0), "placement_gain must be"),
], ids=["a sole", "no knee", "legs differ", "an ankle", "balance key", "balance window", "balance gain"])
def test_a_point_foot_robot_file_that_cannot_be_is_refused_naming_the_key(tmp_path, edit, message):
    data = yaml.safe_load(ROBOT_FILE.read_text())
    data["urdf"] = str(PUBLISHED / "bolt.urdf")
    edit(data)
    path = tmp_path / "bolt.robot.yaml"
    path.write_text(yaml.safe_dump(data))
    with pytest.raises(RobotFileError, match=message):
        load_robot_file(path, directory=tmp_path)


# ---------------------------------------------------------------------- the point-foot balance
def _balance(gait):
    return robots.robot(NAME).evaluation_defaults(gait)["balance"]


def _node_state(gait, k):
    return np.asarray(gait.trajectory["q"][k], dtype=float), np.asarray(gait.trajectory["dq"][k], dtype=float)


def test_the_swing_point_clears_the_floor_by_the_robot_files_arc(loaded, balanced_gait):
    """``swing_arc``: at every interior node the swing point is at least swing_arc sin(pi tau) over the floor."""
    arc = loaded.source.parameters["optimization_bounds"]["swing_arc"]
    model = flat_foot_model(str(loaded.robot.model_file)).pinocchio_model()
    data, swing = model.createData(), model.getFrameId("left_sole")
    times = np.asarray(balanced_gait.trajectory["t"])
    for k in range(1, len(times) - 1):
        pin.framesForwardKinematics(model, data, _node_state(balanced_gait, k)[0])
        assert data.oMf[swing].translation[2] >= arc * math.sin(math.pi * times[k] / times[-1]) - 1e-6


def test_on_the_planned_orbit_the_balance_tracks_the_bezier_outputs(loaded, balanced_gait):
    """At every node of the orbit the base's rotation and height and the swing foot are the plan's, so the
    balance's targets are the gait's outputs (its inverse kinematics and tables agree with the planner)."""
    balance, tracker = _balance(balanced_gait), GaitTracker.from_gait(balanced_gait)
    lift_off = balance.lift_off_offset(tracker, np.asarray(balanced_gait.post_impact_q))
    assert np.abs(lift_off).max() < 1e-6
    times = np.asarray(balanced_gait.trajectory["t"])
    for k, time in enumerate(times):
        tau = time / times[-1]
        outputs = tracker.desired(tau)[0]
        targets = balance.targets(tracker, *_node_state(balanced_gait, k), tau, outputs, lift_off)
        assert np.abs(targets - outputs).max() < 1e-5, k


@pytest.mark.parametrize(("axis", "name"), [(0, "forward"), (1, "sideways")])
def test_a_faster_centre_of_mass_moves_the_swing_foot_further_that_way(loaded, balanced_gait, axis, name):
    """The ALIP placement: more momentum than the orbit's at mid-step puts the swing foot further in its
    direction, and a placement gain of 0 leaves it where the plan has it."""
    balance, tracker = _balance(balanced_gait), GaitTracker.from_gait(balanced_gait)
    middle = len(balanced_gait.trajectory["t"]) // 2
    tau = balanced_gait.trajectory["t"][middle] / balanced_gait.trajectory["t"][-1]
    q, dq = _node_state(balanced_gait, middle)
    faster = dq.copy()
    faster[axis] += 0.1
    model = flat_foot_model(str(loaded.robot.model_file)).pinocchio_model()
    data, swing = model.createData(), model.getFrameId("left_sole")

    def swing_foot(targets):
        moved = q.copy()
        moved[tracker.joint_index] = targets
        pin.framesForwardKinematics(model, data, moved)
        return data.oMf[swing].translation.copy()

    outputs = tracker.desired(tau)[0]
    planned = swing_foot(balance.targets(tracker, q, dq, tau, outputs, np.zeros(3)))
    placed = swing_foot(balance.targets(tracker, q, faster, tau, outputs, np.zeros(3)))
    assert placed[axis] - planned[axis] > 0.005, name
    unplaced = dataclasses.replace(balance, settings=BalanceSettings(placement_gain=0.0))
    assert np.abs(swing_foot(unplaced.targets(tracker, q, faster, tau, outputs, np.zeros(3))) - planned).max() < 1e-6


def test_the_base_rotation_is_the_base_joints_chain():
    model = flat_foot_model(str(robots.robot(NAME).model_file)).pinocchio_model()
    data, rng = model.createData(), np.random.default_rng(3)
    for _ in range(5):
        q = np.zeros(model.nq)
        q[3:6] = rng.uniform(-0.5, 0.5, 3)
        pin.forwardKinematics(model, data, q)
        assert np.abs(data.oMi[6].rotation - base_rotation(*q[3:6])).max() < 1e-12


def test_bolt_walks_in_mujoco_with_the_balance_and_falls_without_it(loaded, balanced_gait):
    """Through the product's path (the robot file's controller, evaluate_gait, MuJoCo): 30 steps, and 20 after a
    0.1 m/s push either way; the same controller without the balance falls."""
    assert evaluate_gait(balanced_gait, engine="mujoco", steps=30).walked
    for push in ("push:0.1@5", "push:-0.1@5"):
        assert evaluate_gait(balanced_gait, engine="mujoco", steps=20, perturbation=push).walked, push
    unbalanced = evaluate_gait(balanced_gait, engine="mujoco", steps=30, controller_options={"balance": None})
    assert not unbalanced.walked and unbalanced.failure.startswith("fell")


def test_the_compiled_controller_leaves_the_balance_to_the_python_one(loaded, balanced_gait):
    """The node's robot settings carry the balance; the compiled tick says it is unavailable (so the control
    process runs the Python one), and the setting crosses into a spawned process (pickled) unchanged."""
    tracker = GaitTracker.from_gait(balanced_gait)
    config = ControllerConfig.for_tracker(tracker, **robots.robot(NAME).controller_settings(balanced_gait))
    assert config.balance is not None
    with pytest.raises(NativeUnavailable, match="no point-foot balance"):
        config_struct(config)
    copy = pickle.loads(pickle.dumps(config)).balance
    middle = len(balanced_gait.trajectory["t"]) // 2
    q, dq = _node_state(balanced_gait, middle)
    dq = dq + 0.05
    tau, outputs = 0.5, tracker.desired(0.5)[0]
    assert np.array_equal(copy.targets(tracker, q, dq, tau, outputs, np.zeros(3)),
                          config.balance.targets(tracker, q, dq, tau, outputs, np.zeros(3)))


def _turned(q, stance_point, heading):
    """The configuration ``q`` turned by ``heading`` about the vertical through ``stance_point``."""
    rotation = base_rotation(0.0, 0.0, heading) @ base_rotation(*q[3:6])
    turned = q.copy()
    turned[4] = math.asin(rotation[0, 2])
    turned[3] = math.atan2(-rotation[1, 2], rotation[2, 2])
    turned[5] = math.atan2(-rotation[0, 1], rotation[0, 0])
    turned[:3] = stance_point + base_rotation(0.0, 0.0, heading) @ (q[:3] - stance_point)
    return turned


def test_a_turned_robot_on_the_orbit_still_tracks_the_bezier_outputs(loaded, balanced_gait):
    """The plan turns with the measured heading about the stance point: the orbit's configurations turned by
    0.3 rad give the outputs as targets and no lift-off offset (the placement off: velocities are not turned)."""
    balance = dataclasses.replace(_balance(balanced_gait), settings=BalanceSettings(placement_gain=0.0))
    tracker = GaitTracker.from_gait(balanced_gait)
    model = flat_foot_model(str(loaded.robot.model_file)).pinocchio_model()
    data, stance = model.createData(), model.getFrameId("right_sole")
    times = np.asarray(balanced_gait.trajectory["t"])
    for k, time in enumerate(times):
        q, dq = _node_state(balanced_gait, k)
        pin.framesForwardKinematics(model, data, q)
        turned = _turned(q, data.oMf[stance].translation.copy(), 0.3)
        if k == 0:
            assert np.abs(balance.lift_off_offset(tracker, turned)).max() < 1e-9
        outputs = tracker.desired(time / times[-1])[0]
        targets = balance.targets(tracker, turned, dq, time / times[-1], outputs, np.zeros(3))
        assert np.abs(targets - outputs).max() < 1e-5, k


def test_a_start_off_the_orbit_commands_the_measured_joints_first(loaded, balanced_gait):
    """The startup blend starts from what the balance asks, so the first command is the measured pose (the
    balance is not counted twice) and the blend then fades onto the balance's targets."""
    tracker = GaitTracker.from_gait(balanced_gait)
    config = ControllerConfig.for_tracker(tracker, **robots.robot(NAME).evaluation_defaults(balanced_gait))
    controller = HzdController(tracker, config)
    q, dq = (np.asarray(balanced_gait.post_impact_q, dtype=float).copy(),
             np.asarray(balanced_gait.post_impact_dq, dtype=float))
    q[tracker.joint_index] += np.array([0.05, -0.04, -0.1, 0.03, 0.06, -0.08])
    controller.update(RobotState(q=q, dq=dq, contact=np.array([True, False]), stamp=0.0, status=0), 0.0)
    assert np.abs(controller.data.last_position - q[tracker.joint_index]).max() < 1e-9
