"""TALOS's legs from the published talos_reduced.urdf (example-robot-data), through a flat-foot robot file: the model
matches Pinocchio on the original URDF, a cold solve plans the paper's cost, the gait passes Pinocchio's check on the
original URDF, and it walks 20 steps in MuJoCo through the controller code every robot uses."""


import numpy as np
import pytest
from flat_foot_checks import (
    PUBLISHED,
    assert_cold_gait_verified_on_urdf,
    assert_walks_twenty_steps,
    planned_gait,
    published_robot,
)

from hzd_core.flat_foot.robot import flat_foot_model

ROBOT_FILE = PUBLISHED / "talos_legs.robot.yaml"
NAME = "talos_legs"
loaded = published_robot(ROBOT_FILE.name, NAME)
torque_gait = planned_gait(NAME, 1.0, 0.0)


def test_the_legs_are_the_urdfs_with_the_upper_body_locked(loaded):
    parameters = loaded.source.parameters
    model = flat_foot_model(str(loaded.robot.model_file))
    # every joint of the published URDF outside the legs is locked, the upper body part of the base
    assert len(parameters["robot_file"]["locked"]) == 20 and model.nq == 18
    assert model.total_mass == pytest.approx(90.272192, abs=1e-9) == pytest.approx(parameters["total_mass"])
    assert parameters["robot_file"]["joints"]["right_hip_sagittal"] == "leg_right_3_joint"
    assert model.actuated[:3] == ("right_hip_transverse", "right_hip_frontal", "right_hip_sagittal")
    assert parameters["segment_lengths"] == pytest.approx(
        {"thigh": 0.38, "shank": 0.325, "ankle_height": 0.107, "hip_below_base": 0.27105})
    # the URDF's legs are mirror images but for unmirrored products of inertia on the hips and ankles
    asymmetry = parameters["mirror_asymmetry"]
    assert asymmetry["mass"] == 0.0 and 0.0 < asymmetry["inertia"] < 0.01 and asymmetry["com"] < 1e-3
    # the transmission of talos.srdf: 1e-5 kg m^2 rotors through 100:1
    assert model.actuator_array("armature") == pytest.approx(np.full(12, 0.1))


def test_the_model_is_pinocchios_on_the_original_urdf(loaded):
    dynamics = loaded.dynamics
    assert dynamics["scale"] > 100.0
    assert dynamics["mass_matrix"] < 1e-9 * dynamics["scale"] and dynamics["bias"] < 1e-9 * dynamics["scale"]


def test_a_cold_solve_plans_a_gait_that_pinocchio_verifies_on_the_original_urdf(loaded, torque_gait):
    assert_cold_gait_verified_on_urdf(loaded, torque_gait)


def test_the_gait_walks_twenty_steps_in_mujoco(loaded, torque_gait):
    assert_walks_twenty_steps(torque_gait)
