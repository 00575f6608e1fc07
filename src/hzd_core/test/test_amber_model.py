"""The CasADi AMBER dynamics against Pinocchio (crba, nonLinearEffects, frame Jacobians, impulseDynamics)."""

import numpy as np
import pinocchio as pin
import pytest
from planar_checks import assert_mass_matrix_and_bias_match_pinocchio, random_states, to_pinocchio

from hzd_core.hybrid import impact_event, reset_map, swing_foot_impact
from hzd_core.planar.model import URDF_FILE, amber_model, amber_urdf, pinocchio_model

TOLERANCE = 1e-8


@pytest.fixture(scope="module")
def models():
    model = amber_model()
    pin_model, index = pinocchio_model(model)
    return model, pin_model, pin_model.createData(), index




def test_committed_urdf_is_generated_from_the_yaml():
    assert URDF_FILE.read_text() == amber_urdf(), "regenerate amber3m.urdf with amber_urdf()"


def test_model_shape_and_reflected_inertia(models):
    model, pin_model, _, _ = models
    assert model.coordinates == ["x", "z", "pitch", "q_hipR", "q_kneeR", "q_hipL", "q_kneeL"]
    assert pin_model.nq == pin_model.nv == 7
    assert model.armature_value == pytest.approx(91.4286**2 * 5.1e-5)
    assert model.total_mass == pytest.approx(21.556, abs=1e-3)
    with pytest.raises(AttributeError):
        model.gravity = 1.0


def test_mass_matrix_and_bias_match_pinocchio(models):
    model, pin_model, data, index = models
    assert_mass_matrix_and_bias_match_pinocchio(model, pin_model, data, index, random_states(), TOLERANCE)


def pinocchio_foot(pin_model, data, qp, vp, index, frame):
    frame_id = pin_model.getFrameId(frame)
    pin.forwardKinematics(pin_model, data, qp, vp, np.zeros_like(vp))
    pin.updateFramePlacements(pin_model, data)
    jacobian = pin.computeFrameJacobian(pin_model, data, qp, frame_id, pin.LOCAL_WORLD_ALIGNED)[[0, 2]]
    drift = pin.getFrameClassicalAcceleration(pin_model, data, frame_id, pin.LOCAL_WORLD_ALIGNED).linear[[0, 2]]
    return data.oMf[frame_id].translation[[0, 2]], jacobian[:, index], drift


@pytest.mark.parametrize("frame, side", [("right_foot", "stance"), ("left_foot", "swing")])
def test_foot_positions_jacobians_and_drift_match_pinocchio(models, frame, side):
    model, pin_model, data, index = models
    position_fn, jacobian_fn, drift_fn = (getattr(model, f"{side}_{what}") for what in ("foot", "jacobian", "drift"))
    for q, dq in random_states():
        position, jacobian, drift = pinocchio_foot(pin_model, data, to_pinocchio(q, index), to_pinocchio(dq, index),
                                                   index, frame)
        np.testing.assert_allclose(np.array(position_fn(q)).ravel(), position, atol=TOLERANCE, rtol=0)
        np.testing.assert_allclose(np.array(jacobian_fn(q)), jacobian, atol=TOLERANCE, rtol=0)
        np.testing.assert_allclose(np.array(drift_fn(q, dq)).ravel(), drift, atol=TOLERANCE, rtol=0)


def test_post_impact_velocity_matches_pinocchio_impulse_dynamics(models):
    model, pin_model, data, index = models
    impact = swing_foot_impact(model).function
    for q, dq in random_states():
        qp, vp = to_pinocchio(q, index), to_pinocchio(dq, index)
        _, jacobian, _ = pinocchio_foot(pin_model, data, qp, vp, index, "left_foot")
        jacobian_pin = np.zeros((2, 7))
        jacobian_pin[:, index] = jacobian
        expected = pin.impulseDynamics(pin_model, data, qp, vp, jacobian_pin, 0.0)[index]
        dq_plus, impulse = impact(q, dq)
        np.testing.assert_allclose(np.array(dq_plus).ravel(), expected, atol=TOLERANCE, rtol=0)
        np.testing.assert_allclose(np.array(impulse).ravel(), data.impulse_c, atol=TOLERANCE, rtol=0)
        # The reset relabels and moves the new stance foot to the origin; its velocity is zero.
        x_plus = reset_map(model, np.concatenate([q, dq]))
        q_plus, dq_plus_relabelled = x_plus[:7], x_plus[7:]
        np.testing.assert_allclose(q_plus[3:], q[[5, 6, 3, 4]])
        assert abs(model.stance_foot(q_plus)[0]) < 1e-12
        np.testing.assert_allclose(np.array(model.stance_jacobian(q_plus) @ dq_plus_relabelled).ravel(), 0, atol=1e-9)


def test_reset_jacobian_is_the_derivative_of_the_reset(models):
    model = models[0]
    q, dq = next(random_states())
    x = np.concatenate([q, dq])
    J = np.array(impact_event(model).reset.jacobian(x))
    step = 1e-6
    for column in range(14):
        e = np.zeros(14)
        e[column] = step
        central = (reset_map(model, x + e) - reset_map(model, x - e)) / (2 * step)
        np.testing.assert_allclose(J[:, column], central, atol=1e-6)
