"""Random planar-biped states and the coordinate map to Pinocchio, shared by the robots' model checks."""

import numpy as np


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
