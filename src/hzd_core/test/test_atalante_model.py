"""The Atalante-like exoskeleton model: numbers, coordinates, mirror symmetry, human attachment."""

import numpy as np
import pinocchio as pin
import pytest

from hzd_core.atalante.model import URDF_FILE, build_model, load_parameters
from hzd_core.flat_foot.model import relabel_matrix
from hzd_core.human import HumanSubject, random_subjects

JOINTS = ["hip_sagittal", "hip_frontal", "hip_transverse", "knee", "ankle_sagittal", "ankle_frontal"]


@pytest.fixture(scope="module")
def empty():
    return build_model()


@pytest.fixture(scope="module")
def pinocchio_empty(empty):
    model = empty.pinocchio_model()
    return model, model.createData()


def random_configurations(model, count, seed):
    rng = np.random.default_rng(seed)
    bounds = np.array([actuator.position for actuator in model.actuators])
    for _ in range(count):
        base = rng.uniform([-0.5, -0.5, 0.5, -0.4, -0.4, -np.pi], [0.5, 0.5, 1.2, 0.4, 0.4, np.pi])
        yield np.r_[base, rng.uniform(bounds[:, 0], bounds[:, 1])]


def symmetric(upper):
    """crba fills the upper triangle only."""
    return np.triu(upper) + np.triu(upper, 1).T


def test_coordinates_are_base_then_right_leg_then_left_leg(empty):
    expected = ["x", "y", "z", "roll", "pitch", "yaw"] + [f"right_{j}" for j in JOINTS] + [f"left_{j}" for j in JOINTS]
    assert list(empty.coordinates) == expected
    assert list(empty.actuated) == expected[6:]
    model = empty.pinocchio_model()
    assert model.nq == model.nv == 18
    assert list(model.names)[1:] == expected


def test_masses_follow_the_public_hints(empty):
    masses = {body.name: body.mass for body in empty.bodies}
    assert empty.total_mass == pytest.approx(75.0)
    assert masses["right_thigh"] == masses["left_thigh"] == pytest.approx(6.4)
    assert masses["right_shank"] == masses["left_shank"] == pytest.approx(4.2)
    assert empty.segment_lengths["thigh"] == empty.segment_lengths["shank"] == pytest.approx(0.415)
    assert pin.computeTotalMass(empty.pinocchio_model()) == pytest.approx(75.0)


def test_actuator_table_derives_torque_per_amp_and_armature(empty):
    knee = next(actuator for actuator in empty.actuators if actuator.joint == "left_knee")
    spec = load_parameters()["joints"]["knee"]
    assert knee.torque_per_amp == pytest.approx(spec["gear_ratio"] * spec["torque_constant"])
    assert knee.armature == pytest.approx(spec["rotor_inertia"] * spec["gear_ratio"] ** 2)
    # a torque limit reachable within the current limit, so both clamps are meaningful
    for actuator in empty.actuators:
        assert actuator.torque_per_amp * actuator.max_current >= actuator.torque


def test_left_ranges_mirror_the_right_ones(empty):
    ranges = {actuator.joint: actuator.position for actuator in empty.actuators}
    for joint in JOINTS:
        right, left = ranges[f"right_{joint}"], ranges[f"left_{joint}"]
        if joint in ("hip_frontal", "hip_transverse", "ankle_frontal"):
            assert left == (-right[1], -right[0])
        else:
            assert left == right


def test_standing_configuration_puts_both_soles_flat_on_the_ground(empty, pinocchio_empty):
    model, data = pinocchio_empty
    q = empty.standing_configuration()
    pin.framesForwardKinematics(model, data, q)
    for leg, points in empty.contact_frames.items():
        for point, frame in points.items():
            placement = data.oMf[model.getFrameId(frame)]
            assert placement.translation[2] == pytest.approx(0.0, abs=1e-12), (leg, point)
            np.testing.assert_allclose(placement.rotation, np.eye(3), atol=1e-12)
    right = data.oMf[model.getFrameId("right_sole_front_left")].translation
    left = data.oMf[model.getFrameId("left_sole_back_right")].translation
    assert right[1] - left[1] == pytest.approx(-0.22 + 0.16)     # hip width minus sole width
    assert right[0] - left[0] == pytest.approx(0.30)             # sole length


def test_relabel_swaps_legs_and_negates_lateral_coordinates(empty):
    matrix = empty.relabel
    np.testing.assert_array_equal(matrix @ matrix, np.eye(18))
    index = {name: i for i, name in enumerate(empty.coordinates)}
    q = np.arange(1.0, 19.0)
    mirrored = matrix @ q
    for name in ("y", "roll", "yaw"):
        assert mirrored[index[name]] == -q[index[name]]
    for name in ("x", "z", "pitch"):
        assert mirrored[index[name]] == q[index[name]]
    assert mirrored[index["right_knee"]] == q[index["left_knee"]]
    assert mirrored[index["left_hip_frontal"]] == -q[index["right_hip_frontal"]]
    assert mirrored[index["right_ankle_frontal"]] == -q[index["left_ankle_frontal"]]
    assert not empty.relabel.flags.writeable
    np.testing.assert_array_equal(relabel_matrix(empty.coordinates), matrix)


def test_relabelled_configuration_is_the_mirror_image(empty, pinocchio_empty):
    """Left-leg frames at R q are the right-leg frames at q reflected in the x-z plane."""
    model, data = pinocchio_empty
    mirror = np.diag([1.0, -1.0, 1.0])
    for q in random_configurations(empty, 5, seed=3):
        pin.framesForwardKinematics(model, data, q)
        right = {point: data.oMf[model.getFrameId(frame)].copy()
                 for point, frame in empty.contact_frames["right"].items()}
        com = pin.centerOfMass(model, data, q).copy()
        pin.framesForwardKinematics(model, data, empty.relabel @ q)
        for point, frame in empty.contact_frames["left"].items():
            mirrored_point = point.replace("left", "tmp").replace("right", "left").replace("tmp", "right")
            placement = data.oMf[model.getFrameId(frame)]
            np.testing.assert_allclose(placement.translation, mirror @ right[mirrored_point].translation, atol=1e-12)
            np.testing.assert_allclose(placement.rotation, mirror @ right[mirrored_point].rotation @ mirror, atol=1e-12)
        np.testing.assert_allclose(pin.centerOfMass(model, data, empty.relabel @ q), mirror @ com, atol=1e-12)


def test_mass_matrix_is_invariant_under_the_relabelling(empty, pinocchio_empty):
    model, data = pinocchio_empty
    for q in random_configurations(empty, 3, seed=4):
        mass = pin.crba(model, data, q).copy()
        mirrored = pin.crba(model, data, empty.relabel @ q).copy()
        np.testing.assert_allclose(symmetric(mirrored), empty.relabel @ symmetric(mass) @ empty.relabel, atol=1e-10)


def test_urdf_describes_the_same_bodies(empty, pinocchio_empty):
    """Pinocchio's URDF parser orders the legs alphabetically: compare through a permutation."""
    model, data = pinocchio_empty
    parsed = pin.buildModelFromXML(empty.urdf)
    parsed_data = parsed.createData()
    order = [list(empty.coordinates).index(name) for name in list(parsed.names)[1:]]
    assert pin.computeTotalMass(parsed) == pytest.approx(empty.total_mass)
    for q in random_configurations(empty, 3, seed=5):
        np.testing.assert_allclose(pin.centerOfMass(parsed, parsed_data, q[order]),
                                   pin.centerOfMass(model, data, q), atol=1e-12)
        pin.framesForwardKinematics(parsed, parsed_data, q[order])
        pin.framesForwardKinematics(model, data, q)
        for frame in ("right_sole_front_left", "left_sole"):
            np.testing.assert_allclose(parsed_data.oMf[parsed.getFrameId(frame)].translation,
                                       data.oMf[model.getFrameId(frame)].translation, atol=1e-12)


def test_crba_includes_the_reflected_rotor_inertia(empty, pinocchio_empty):
    model, data = pinocchio_empty
    q = empty.standing_configuration()
    with_armature = pin.crba(model, data, q).diagonal().copy()
    bare = empty.pinocchio_model()
    bare.armature = np.zeros(18)
    without = pin.crba(bare, bare.createData(), q).diagonal()
    np.testing.assert_allclose(with_armature - without, np.r_[np.zeros(6), empty.actuator_array("armature")])


def test_subject_adds_mass_and_adjusts_segment_lengths(pinocchio_empty):
    subject = HumanSubject(height=1.80, mass=80.0, thigh_length=0.44, shank_length=0.45)
    model = build_model(subject)
    assert model.total_mass == pytest.approx(75.0 + 80.0)
    assert model.segment_lengths["thigh"] == 0.44 and model.segment_lengths["shank"] == 0.45
    pinocchio_model = model.pinocchio_model()
    data = pinocchio_model.createData()
    q = np.zeros(18)
    pin.framesForwardKinematics(pinocchio_model, data, q)
    knee = data.oMf[pinocchio_model.getFrameId("right_shank")].translation
    sole = data.oMf[pinocchio_model.getFrameId("right_sole")].translation
    assert knee[2] == pytest.approx(-0.44) and sole[2] == pytest.approx(-0.44 - 0.45 - 0.10)
    # thigh: exo 6.4 kg with COM 0.40 * 0.44 below the hip (and 5 cm outward), human 8.0 kg at 0.433 * 0.44
    thigh = next(body for body in model.bodies if body.name == "right_thigh")
    assert thigh.mass == pytest.approx(14.4)
    assert thigh.com[2] == pytest.approx(-(6.4 * 0.40 * 0.44 + 8.0 * 0.433 * 0.44) / 14.4)
    assert thigh.com[1] == pytest.approx(-6.4 * 0.05 / 14.4)
    # and the human's mass raises the pelvis COM: HAT (54.24 kg) sits above the hip
    pelvis = next(body for body in model.bodies if body.name == "pelvis")
    assert pelvis.mass == pytest.approx(39.6 + 54.24)


def test_subject_outside_the_exoskeleton_adjustment_range_is_refused():
    with pytest.raises(ValueError, match="thigh length .* adjustment range"):
        build_model(HumanSubject(height=1.90, mass=80.0, thigh_length=0.53))


def test_every_random_subject_fits_the_exoskeleton():
    parameters = load_parameters()
    for subject in random_subjects(300, seed=59):
        model = build_model(subject, parameters=parameters)
        assert model.total_mass == pytest.approx(75.0 + subject.mass)


def test_model_is_immutable(empty):
    with pytest.raises(AttributeError):
        empty.subject = HumanSubject(height=1.7, mass=70.0)
    with pytest.raises(TypeError):
        empty.parameters["gravity"] = 1.0


def test_the_committed_urdf_is_the_empty_exoskeletons_and_has_visuals(empty):
    assert URDF_FILE.read_text() == empty.urdf, "regenerate atalante.urdf from build_model().urdf"
    model = pin.buildModelFromXML(empty.urdf)
    visuals = pin.buildGeomFromUrdfString(model, empty.urdf, pin.GeometryType.VISUAL)
    drawn = {model.frames[item.parentFrame].name for item in visuals.geometryObjects}
    assert {"pelvis", "right_thigh", "left_shank", "right_foot"} <= drawn


def test_a_wearer_is_drawn_inside_the_exoskeleton():
    urdf = build_model(HumanSubject(1.80, 80.0)).urdf
    visuals = pin.buildGeomFromUrdfString(pin.buildModelFromXML(urdf), urdf, pin.GeometryType.VISUAL)
    assert visuals.ngeoms > pin.buildGeomFromUrdfString(
        pin.buildModelFromXML(build_model().urdf), build_model().urdf, pin.GeometryType.VISUAL).ngeoms
    assert urdf.count('material name="wearer"') >= 5          # trunk, two thighs, two shanks
