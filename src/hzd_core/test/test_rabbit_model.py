"""RABBIT, the third robot, from nothing but rabbit.yaml: its planar dynamics against Pinocchio (crba,
nonLinearEffects, foot frames) on the URDF written from the same numbers, and the committed rabbit.urdf."""

import numpy as np
import pinocchio as pin
import pytest
from planar_checks import assert_mass_matrix_and_bias_match_pinocchio, random_states, to_pinocchio

from hzd_core.models import MODEL_FILES, model_file_for
from hzd_core.planar.model import amber_urdf, load_parameters, pinocchio_model, planar_model, urdf_file_for

TOLERANCE = 1e-9


@pytest.fixture(scope="module")
def models():
    model = planar_model("rabbit")
    pin_model, index = pinocchio_model(model)
    return model, pin_model, pin_model.createData(), index




def test_rabbit_is_registered_and_built_from_its_own_file(models):
    model, pin_model, _, _ = models
    assert model_file_for("rabbit") == MODEL_FILES["rabbit"]
    assert model.name == "rabbit" and model.model_file == str(MODEL_FILES["rabbit"].resolve())
    assert pin_model.nq == pin_model.nv == 7
    # Westervelt et al. 2007, Table 6.3: 12 + 2 (6.8 + 3.2) kg, reflected rotor inertia 50^2 * 3.32e-4 kg m^2
    assert model.total_mass == pytest.approx(32.0)
    assert model.armature_value == pytest.approx(0.83)
    assert model.phase_coefficients[[2, 3, 4]] == pytest.approx([0.8, 0.8, 0.4])
    # standing straight, the feet are the two link lengths below the hip
    assert np.array(model.stance_foot(np.zeros(7))).ravel() == pytest.approx([0.0, -0.8])


def test_committed_urdf_is_generated_from_the_yaml():
    assert urdf_file_for("rabbit").read_text() == amber_urdf(load_parameters(MODEL_FILES["rabbit"])), \
        "regenerate rabbit.urdf with amber_urdf(load_parameters(MODEL_FILES['rabbit']))"


def test_mass_matrix_and_bias_match_pinocchio(models):
    model, pin_model, data, index = models
    states = random_states(seed=11, speed=3.0)
    assert_mass_matrix_and_bias_match_pinocchio(model, pin_model, data, index, states, TOLERANCE)


@pytest.mark.parametrize("frame, side", [("right_foot", "stance"), ("left_foot", "swing")])
def test_feet_match_pinocchio(models, frame, side):
    model, pin_model, data, index = models
    frame_id = pin_model.getFrameId(frame)
    for q, _ in random_states(seed=11, speed=3.0):
        pin.framesForwardKinematics(pin_model, data, to_pinocchio(q, index))
        position = data.oMf[frame_id].translation[[0, 2]]
        np.testing.assert_allclose(np.array(getattr(model, f"{side}_foot")(q)).ravel(), position, atol=TOLERANCE)
