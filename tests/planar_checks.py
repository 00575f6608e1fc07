"""The planar bipeds' model checks against Pinocchio (AMBER-3M, RABBIT): random states, the coordinate
map, and the mass matrix and bias comparison, written once."""

import numpy as np
import pinocchio as pin


def random_states(count=5, seed=3, speed=2.0):
    """(q, dq) pairs: base x, z within 0.5 m, pitch within 0.3 rad, joints within 1 rad; rates up to ``speed``."""
    rng = np.random.default_rng(seed)
    for _ in range(count):
        q = np.concatenate([rng.uniform(-0.5, 0.5, 2), rng.uniform(-0.3, 0.3, 1), rng.uniform(-1.0, 1.0, 4)])
        yield q, rng.uniform(-speed, speed, 7)


def to_pinocchio(vector, index):
    """A vector in our coordinate order, reordered to Pinocchio's (``index`` from ``pinocchio_model``)."""
    out = np.zeros(len(index))
    out[index] = vector
    return out


def assert_mass_matrix_and_bias_match_pinocchio(model, pin_model, data, index, states, tolerance):
    """``model.mass_matrix`` against Pinocchio's crba and ``model.bias`` against nonLinearEffects."""
    for q, dq in states:
        qp, vp = to_pinocchio(q, index), to_pinocchio(dq, index)
        crba = pin.crba(pin_model, data, qp)
        crba = np.triu(crba) + np.triu(crba, 1).T          # crba fills the upper triangle only
        np.testing.assert_allclose(np.array(model.mass_matrix(q)), crba[np.ix_(index, index)], atol=tolerance, rtol=0)
        nle = pin.nonLinearEffects(pin_model, data, qp, vp)[index]
        np.testing.assert_allclose(np.array(model.bias(q, dq)).ravel(), nle, atol=tolerance, rtol=0)
