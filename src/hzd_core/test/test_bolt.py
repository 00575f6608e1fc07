"""ODRI Bolt from the published bolt.urdf (example-robot-data), through a point-foot robot file: the model matches
Pinocchio on the original URDF, a cold solve plans the paper's cost with the contact a point (three rows, a force),
the gait's outputs pass through its nodes, and Pinocchio verifies it on the original URDF."""


import pytest
import yaml
from flat_foot_checks import PUBLISHED, assert_cold_gait_verified_on_urdf, planned_gait, published_robot

from hzd_core import robots
from hzd_core.flat_foot.gait import FlatFootGaitProblem
from hzd_core.flat_foot.robot import flat_foot_model
from hzd_core.flat_foot.robot_file import verify_gait
from hzd_core.gait_model_check import ALL_FIGURES, check_on_model
from hzd_core.models.robot_file_common import RobotFileError
from hzd_core.models.robot_files import load_robot_file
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
], ids=["a sole", "no knee", "legs differ", "an ankle"])
def test_a_point_foot_robot_file_that_cannot_be_is_refused_naming_the_key(tmp_path, edit, message):
    data = yaml.safe_load(ROBOT_FILE.read_text())
    data["urdf"] = str(PUBLISHED / "bolt.urdf")
    edit(data)
    path = tmp_path / "bolt.robot.yaml"
    path.write_text(yaml.safe_dump(data))
    with pytest.raises(RobotFileError, match=message):
        load_robot_file(path, directory=tmp_path)
