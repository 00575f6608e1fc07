"""CasADi dynamics and sole kinematics of the exoskeleton against Pinocchio (same model, same coordinates)."""

import numpy as np
import pinocchio as pin
import pytest

from hzd_core.atalante.model import build_model
from hzd_core.flat_foot.symbolic import AtalanteSymbolic
from hzd_core.human import random_subjects

CASES = {"empty": None, "subject": random_subjects(1, seed=57)[0]}


@pytest.fixture(scope="module", params=sorted(CASES))
def pair(request):
    model = build_model(CASES[request.param])
    pinocchio_model = model.pinocchio_model()
    return model, AtalanteSymbolic(model), pinocchio_model, pinocchio_model.createData()


def random_states(count, seed):
    rng = np.random.default_rng(seed)
    for _ in range(count):
        q = np.r_[rng.uniform(-0.5, 0.5, 3), rng.uniform(-0.6, 0.6, 3), rng.uniform(-0.8, 0.8, 12)]
        yield q, rng.uniform(-2.0, 2.0, 18), rng.uniform(-5.0, 5.0, 18)


def test_mass_matrix_and_bias_match_pinocchio(pair):
    _, symbolic, model, data = pair
    for q, dq, _ in random_states(4, seed=1):
        upper = pin.crba(model, data, q)
        np.testing.assert_allclose(np.array(symbolic.mass_matrix(q)), np.triu(upper) + np.triu(upper, 1).T,
                                   atol=1e-9)
        np.testing.assert_allclose(np.array(symbolic.bias(q, dq)).ravel(), pin.nonLinearEffects(model, data, q, dq),
                                   atol=1e-9)


def test_inverse_dynamics_matches_pinocchio_including_armature(pair):
    _, symbolic, model, data = pair
    for q, dq, ddq in random_states(4, seed=2):
        np.testing.assert_allclose(np.array(symbolic.rnea(q, dq, ddq)).ravel(), pin.rnea(model, data, q, dq, ddq),
                                   atol=1e-8)
    # the armature is really in there: a unit knee acceleration at rest costs at least the reflected inertia
    knee = list(pair[0].coordinates).index("left_knee")
    ddq = np.zeros(18)
    ddq[knee] = 1.0
    with_gravity = np.array(symbolic.rnea(np.zeros(18), np.zeros(18), ddq)).ravel()
    static = np.array(symbolic.rnea(np.zeros(18), np.zeros(18), np.zeros(18))).ravel()
    assert with_gravity[knee] - static[knee] > pair[0].actuators[knee - 6].armature


def test_sole_frames_and_jacobians_match_pinocchio(pair):
    model_description, symbolic, model, data = pair
    names = [frame for points in model_description.contact_frames.values() for frame in points.values()]
    assert sorted(symbolic.frame_names) == sorted(names)
    for q, _, _ in random_states(3, seed=3):
        pin.framesForwardKinematics(model, data, q)
        pin.computeJointJacobians(model, data, q)
        positions = np.array(symbolic.frame_position(q))
        for name in names:
            frame = model.getFrameId(name)
            np.testing.assert_allclose(positions[:, symbolic.frame_index(name)], data.oMf[frame].translation,
                                       atol=1e-12)
            np.testing.assert_allclose(np.array(symbolic.frame_rotation(name)(q)), data.oMf[frame].rotation,
                                       atol=1e-12)
            np.testing.assert_allclose(np.array(symbolic.sole_jacobian(name)(q)),
                                       pin.getFrameJacobian(model, data, frame, pin.LOCAL_WORLD_ALIGNED), atol=1e-12)
        np.testing.assert_allclose(np.array(symbolic.center_of_mass(q)).ravel(), pin.centerOfMass(model, data, q),
                                   atol=1e-12)


def test_gravity_alone_needs_the_weight_on_z(pair):
    """At rest, the force on the vertical base coordinate is m g (the whole exoskeleton hangs on it)."""
    model_description, symbolic, _, _ = pair
    static = np.array(symbolic.bias(model_description.standing_configuration(), np.zeros(18))).ravel()
    assert static[2] == pytest.approx(model_description.total_mass * model_description.gravity)
    assert static[0] == pytest.approx(0.0, abs=1e-9) and static[1] == pytest.approx(0.0, abs=1e-9)


def test_flat_foot_impact_stops_the_sole_and_loses_energy(pair):
    _, symbolic, _, _ = pair
    impact = symbolic.impact("left_sole")
    jacobian = symbolic.sole_jacobian("left_sole")
    for q, dq_minus, _ in random_states(3, seed=4):
        dq_plus, impulse = (np.array(value).ravel() for value in impact(q, dq_minus))
        sole_twist_before = np.array(jacobian(q)) @ dq_minus
        assert np.linalg.norm(sole_twist_before) > 0.1
        np.testing.assert_allclose(np.array(jacobian(q)) @ dq_plus, 0.0, atol=1e-9)          # it sticks
        mass = np.array(symbolic.mass_matrix(q))
        np.testing.assert_allclose(mass @ (dq_plus - dq_minus), np.array(jacobian(q)).T @ impulse, atol=1e-8)
        assert dq_plus @ mass @ dq_plus < dq_minus @ mass @ dq_minus                          # plastic: energy lost
