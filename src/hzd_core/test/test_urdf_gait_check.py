"""Pinocchio's check of a flat-foot gait on a URDF (hzd_core.flat_foot.urdf_check), on real gaits and URDFs.

The exoskeleton's gait is planned here by its NLP (torque-optimal, w = (1, 0): seconds) and saved to a gait
file; its URDF (hzd_core.atalante.model) is rewritten with the pelvis as root link -- the base chain
removed -- so that Pinocchio's own parser builds the floating base from it, as it will for a robot's
published URDF. Every figure must be at the solver's tolerance on the planned gait, and each perturbation
must move its figure. TALOS's published URDF (example-robot-data) checks the floating model of a real robot
description.
"""

from __future__ import annotations

import dataclasses
import math
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from hzd_core.atalante.model import build_model
from hzd_core.atalante.problem import atalante_gait_problem
from hzd_core.flat_foot.gait import flat_foot_gait_metrics, solution_to_gait
from hzd_core.flat_foot.model import BASE_COORDINATES
from hzd_core.flat_foot.urdf_check import floating_model, verify_flat_foot_gait
from hzd_core.gait import Gait

TALOS_URDF = Path(__file__).resolve().parents[1] / "hzd_core" / "models" / "published" / "talos_reduced.urdf"
TALOS_LEGS = [f"leg_{side}_{i}_joint" for side in ("left", "right") for i in range(1, 7)]
TALOS_MASS = 90.27                     # kg, the URDF's links summed (published with the robot)
SOLES = {"right_sole": ("right_sole", (0.0, 0.0, 0.0)), "left_sole": ("left_sole", (0.0, 0.0, 0.0))}
# Solver tolerance on the figures: IPOPT converged to constraint violations below 1e-9 in SI units, the
# exoskeleton's wrench is ~600 N, and J_Delta is differentiated numerically (see FD_STEP).
DYNAMICS_TOLERANCE = 1e-6              # N, N m
KINEMATICS_TOLERANCE = 1e-7            # m, rad, m/s^2, and the state's units for the periodicity
SALTATION_TOLERANCE = 1e-6             # relative


def pelvis_rooted_urdf(urdf: str) -> str:
    """The exoskeleton's URDF without ``world``, the massless base links and the six base joints."""
    root = ET.fromstring(urdf)
    base_links = {"world", *(f"base_{name}_link" for name in BASE_COORDINATES[:5])}
    for element in list(root):
        if (element.tag == "link" and element.get("name") in base_links) or \
                (element.tag == "joint" and element.get("name") in BASE_COORDINATES):
            root.remove(element)
    return ET.tostring(root, encoding="unicode")


def symmetric(upper: np.ndarray) -> np.ndarray:
    """The mass matrix from crba's upper triangle."""
    return np.triu(upper) + np.triu(upper, 1).T


def urdf_mass(path: Path) -> float:
    return sum(float(mass.get("value")) for mass in ET.parse(path).getroot().iter("mass"))


@pytest.fixture(scope="module")
def exoskeleton():
    return build_model()


@pytest.fixture(scope="module")
def urdf_file(exoskeleton, tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("urdf") / "atalante_pelvis.urdf"
    path.write_text(pelvis_rooted_urdf(exoskeleton.urdf))
    return path


@pytest.fixture(scope="module")
def gait(tmp_path_factory) -> Gait:
    """The torque-optimal gait through a gait file (what a check reads in use)."""
    problem = atalante_gait_problem(with_saltation=False)
    solution = problem.solve(w1=1.0, w2=0.0)
    assert solution.converged, solution.status
    planned = solution_to_gait(problem, solution, weights={"w1": 1.0, "w2": 0.0},
                               metrics=flat_foot_gait_metrics(problem, solution))
    return Gait.load(planned.save(tmp_path_factory.mktemp("gait") / "torque_gait.yaml"))


def verify(gait, urdf_file, exoskeleton, **changes):
    """The check with the exoskeleton's mapping: its joint names are the URDF's, its rotor inertia as armature."""
    arguments = {"joints": {name: name for name in gait.coordinates[6:]}, "locked": {}, "soles": SOLES,
                 "gravity": exoskeleton.gravity,
                 "armature": {actuator.joint: actuator.armature for actuator in exoskeleton.actuators}}
    return verify_flat_foot_gait(gait, urdf_file, **{**arguments, **changes})


def with_trajectory(gait, key: str, row: int, column: int, change: float) -> Gait:
    trajectory = {name: np.array(values) for name, values in gait.trajectory.items()}
    trajectory[key][row, column] += change
    return dataclasses.replace(gait, trajectory=trajectory)


# ---------------------------------------------------------------------- the model
def test_floating_model_is_the_exoskeletons_own_chain(exoskeleton, urdf_file):
    """From the pelvis-rooted URDF, Pinocchio's parser and the base chain give the exoskeleton's own model:
    the same mass matrix and inverse dynamics at a random state (its own joint order: right leg first)."""
    armature = {actuator.joint: actuator.armature for actuator in exoskeleton.actuators}
    checked = floating_model(urdf_file, gravity=exoskeleton.gravity, armature=armature)
    reference = exoskeleton.pinocchio_model()
    assert list(checked.names)[1:7] == list(BASE_COORDINATES)
    order = np.array([checked.joints[checked.getJointId(name)].idx_v for name in reference.names[1:]])
    assert sorted(order) != list(order), "the parser's order (left leg first) should differ from the model's"
    rng = np.random.default_rng(3)
    q, dq, ddq = (rng.uniform(-0.5, 0.5, reference.nv) for _ in range(3))

    def permuted(vector):
        out = np.empty(reference.nv)
        out[order] = vector
        return out

    checked_data, reference_data = checked.createData(), reference.createData()
    mass = symmetric(pin.crba(checked, checked_data, permuted(q)))
    np.testing.assert_allclose(mass[np.ix_(order, order)], symmetric(pin.crba(reference, reference_data, q)),
                               atol=1e-12)
    tau = pin.rnea(checked, checked_data, permuted(q), permuted(dq), permuted(ddq))[order]
    np.testing.assert_allclose(tau, pin.rnea(reference, reference_data, q, dq, ddq), atol=1e-10)


def test_talos_legs_on_a_floating_base_keep_the_urdfs_mass():
    locked = {name: 0.0 for name in pin.buildModelFromUrdf(str(TALOS_URDF)).names[1:] if name not in TALOS_LEGS}
    model = floating_model(TALOS_URDF, locked=locked)
    assert list(model.names)[1:7] == list(BASE_COORDINATES)
    assert sorted(model.names[7:]) == sorted(TALOS_LEGS)
    assert model.nq == model.nv == 18
    assert all(model.existFrame(frame) for frame in ("left_sole_link", "right_sole_link"))
    assert pin.computeTotalMass(model) == pytest.approx(urdf_mass(TALOS_URDF), rel=1e-12)
    assert pin.computeTotalMass(model) == pytest.approx(TALOS_MASS, abs=0.005)


def test_talos_base_chain_matches_a_free_flyer_at_zero_base_angles():
    """At zero roll, pitch and yaw the Euler rates are the base's angular velocity and its position rates its
    linear velocity (local = world axes): the mass matrix and the gravity torques are those of Pinocchio's
    free-flyer model of the same URDF, at any leg angles."""
    locked = {name: 0.0 for name in pin.buildModelFromUrdf(str(TALOS_URDF)).names[1:] if name not in TALOS_LEGS}
    chain = floating_model(TALOS_URDF, locked=locked)
    full = pin.buildModelFromUrdf(str(TALOS_URDF), pin.JointModelFreeFlyer())
    free_flyer = pin.buildReducedModel(full, [full.getJointId(name) for name in locked], pin.neutral(full))
    legs = np.random.default_rng(5).uniform(-0.4, 0.4, 12)
    q_chain = np.concatenate([[0.1, -0.2, 1.0, 0.0, 0.0, 0.0], legs])
    q_free = np.concatenate([[0.1, -0.2, 1.0, 0.0, 0.0, 0.0, 1.0], legs])
    assert list(chain.names[7:]) == list(free_flyer.names[2:])
    chain_data, free_data = chain.createData(), free_flyer.createData()
    np.testing.assert_allclose(symmetric(pin.crba(chain, chain_data, q_chain)),
                               symmetric(pin.crba(free_flyer, free_data, q_free)), atol=1e-12)
    np.testing.assert_allclose(pin.computeGeneralizedGravity(chain, chain_data, q_chain),
                               pin.computeGeneralizedGravity(free_flyer, free_data, q_free), atol=1e-10)


# ---------------------------------------------------------------------- the planned gait
def test_a_planned_gait_passes_at_solver_tolerance(gait, urdf_file, exoskeleton):
    figures = verify(gait, urdf_file, exoskeleton)
    assert figures["dynamics_residual"] < DYNAMICS_TOLERANCE
    for name in ("stance_acceleration", "guard_height", "guard_flatness", "periodicity"):
        assert figures[name] < KINEMATICS_TOLERANCE, (name, figures[name])
    assert figures["saltation_reported"] == gait.metrics["saltation_norm"]
    assert figures["saltation_difference"] < SALTATION_TOLERANCE
    assert figures["locked_at_zero"] == []
    # the NLP holds the stance sole at the acceleration level at the nodes only: its position drifts between
    # them by what the planner reports (its figure is the largest component, this one the distance)
    reported = gait.metrics["stance_sole_drift"]
    assert reported - 1e-9 <= figures["stance_drift"] <= math.sqrt(3) * reported + 1e-9


def test_the_urdf_has_no_rotor_inertia(gait, urdf_file, exoskeleton):
    """Without the armature the planner added, the URDF's mass matrix is not the planner's: the check says so."""
    figures = verify(gait, urdf_file, exoskeleton, armature=None)
    assert figures["dynamics_residual"] > 1.0
    assert figures["periodicity"] > 1e-2


def test_a_torque_off_by_one_newton_metre_fails(gait, urdf_file, exoskeleton):
    knee = gait.actuated.index("left_knee")
    figures = verify(with_trajectory(gait, "u", 4, knee, 1.0), urdf_file, exoskeleton)
    assert figures["dynamics_residual"] == pytest.approx(1.0, abs=DYNAMICS_TOLERANCE)


def test_a_swing_sole_five_millimetres_up_at_impact_fails(gait, urdf_file, exoskeleton):
    """The whole robot 5 mm higher at the last node (base z): the swing sole misses the ground by 5 mm."""
    figures = verify(with_trajectory(gait, "q", -1, gait.coordinates.index("z"), 5e-3), urdf_file, exoskeleton)
    assert figures["guard_height"] == pytest.approx(5e-3, abs=KINEMATICS_TOLERANCE)
    assert figures["stance_drift"] >= 5e-3 - KINEMATICS_TOLERANCE      # the stance sole moves with the base


def test_a_stance_sole_moving_at_a_node_fails(gait, urdf_file, exoskeleton):
    """0.1 m/s more of forward base velocity at one node moves the stance sole centre by as much (at the
    nodes the planned gait holds it at the acceleration level only: its own figure is not zero)."""
    planned = verify(gait, urdf_file, exoskeleton)["stance_velocity"]
    moved = verify(with_trajectory(gait, "dq", 3, gait.coordinates.index("x"), 0.1), urdf_file, exoskeleton)
    assert moved["stance_velocity"] >= 0.1 - planned


def test_a_relabelling_that_does_not_swap_the_legs_fails(gait, urdf_file, exoskeleton):
    figures = verify(dataclasses.replace(gait, relabel=np.eye(len(gait.coordinates))), urdf_file, exoskeleton)
    assert figures["periodicity"] > 0.1


def test_a_doubled_reported_saltation_norm_fails(gait, urdf_file, exoskeleton):
    doubled = dataclasses.replace(gait, metrics={**gait.metrics, "saltation_norm": 2 * gait.metrics["saltation_norm"]})
    assert verify(doubled, urdf_file, exoskeleton)["saltation_difference"] == pytest.approx(1.0, abs=1e-6)


def test_no_reported_norm_gives_no_difference(gait, urdf_file, exoskeleton):
    metrics = {key: value for key, value in gait.metrics.items() if key != "saltation_norm"}
    figures = verify(dataclasses.replace(gait, metrics=metrics), urdf_file, exoskeleton)
    assert figures["saltation_reported"] is None and figures["saltation_difference"] is None
    assert figures["saltation_norm"] == pytest.approx(gait.metrics["saltation_norm"], rel=SALTATION_TOLERANCE)


def test_a_joint_neither_mapped_nor_locked_is_locked_at_zero_and_listed(gait, exoskeleton, tmp_path):
    """A massless extra joint (a sensor mount, say) changes nothing but is named in the result."""
    root = ET.fromstring(pelvis_rooted_urdf(exoskeleton.urdf))
    ET.SubElement(root, "link", name="mount")
    joint = ET.SubElement(root, "joint", name="mount_joint", type="revolute")
    ET.SubElement(joint, "parent", link="pelvis")
    ET.SubElement(joint, "child", link="mount")
    ET.SubElement(joint, "axis", xyz="0 0 1")
    ET.SubElement(joint, "limit", lower="-1", upper="1", effort="1", velocity="1")
    path = tmp_path / "with_mount.urdf"
    path.write_text(ET.tostring(root, encoding="unicode"))
    figures = verify(gait, path, exoskeleton)
    assert figures["locked_at_zero"] == ["mount_joint"]
    assert figures["dynamics_residual"] < DYNAMICS_TOLERANCE and figures["periodicity"] < KINEMATICS_TOLERANCE


# ---------------------------------------------------------------------- bad input
def _renamed_joint(gait):
    joints = {name: name for name in gait.coordinates[6:]}
    joints["left_knee"] = "left_knee_joint"
    return {"joints": joints}


def _missing_sole(gait):
    return {"soles": {**SOLES, "left_sole": ("left_sole_link", (0.0, 0.0, 0.0))}}


def _unknown_lock(gait):
    return {"locked": {"torso_1_joint": 0.0}}


@pytest.mark.parametrize(("changes", "message"), [
    (_renamed_joint, r"joints names \['left_knee_joint'\] are not joints of atalante_pelvis.urdf"),
    (_missing_sole, r"sole 'left_sole': no frame 'left_sole_link' in atalante_pelvis.urdf"),
    (_unknown_lock, r"locked names \['torso_1_joint'\] are not joints"),
], ids=["wrong joint name", "missing sole frame", "unknown locked joint"])
def test_a_mismatched_name_is_one_line(gait, urdf_file, exoskeleton, changes, message):
    with pytest.raises(ValueError, match=message) as error:
        verify(gait, urdf_file, exoskeleton, **changes(gait))
    assert "\n" not in str(error.value)


def test_a_gait_of_another_shape_is_one_line(gait, urdf_file, exoskeleton):
    trajectory = {key: value for key, value in gait.trajectory.items() if key != "contact_force"}
    with pytest.raises(ValueError, match=r"the gait's trajectory has no contact_force;") as error:
        verify(dataclasses.replace(gait, trajectory=trajectory), urdf_file, exoskeleton)
    assert "\n" not in str(error.value)
