"""The default joint gains give a stable, reasonably damped discrete-time loop on AMBER-3M's joints."""

import numpy as np
import yaml

from hzd_core.amber3m.synthetic import AMBER_MODEL
from hzd_core.control import DEFAULT_KD, DEFAULT_KD_DAMPING, DEFAULT_KP


def joint_inertias():
    """Smallest and largest inertia a joint drives: rotor (reflected) + shin about the knee,
    rotor + whole leg about the hip (swing leg, knee straight)."""
    model = yaml.safe_load(AMBER_MODEL.read_text())
    transmission, thigh, shin = model["transmission"], model["thigh"], model["shin"]
    rotor = transmission["gear_ratio"] ** 2 * transmission["rotor_inertia"]
    knee = rotor + shin["inertia_yy"] + shin["mass"] * shin["com_below_knee"] ** 2
    hip = (rotor + thigh["inertia_yy"] + thigh["mass"] * thigh["com_below_hip"] ** 2 + shin["inertia_yy"]
           + shin["mass"] * (thigh["length"] + shin["com_below_knee"]) ** 2)
    return knee, hip


def closed_loop_poles(kp, kd, inertia, dt=0.001):
    """I ddq = u, u held over a tick and computed from the state one tick old (the loop's delay).

    State (q, dq, u_applied); exact zero-order-hold discretisation of the double integrator."""
    a = np.array([[1.0, dt, dt**2 / (2 * inertia)], [0.0, 1.0, dt / inertia], [-kp, -kd, 0.0]])
    return np.linalg.eigvals(a)


def damping_ratio(kp, kd, inertia):
    return kd / (2.0 * np.sqrt(kp * inertia))


def test_default_gains_are_stable_and_damped():
    for inertia in joint_inertias():
        poles = closed_loop_poles(DEFAULT_KP, DEFAULT_KD, inertia)
        assert np.max(np.abs(poles)) < 0.995                # stable with the tick's delay, with margin
        assert 0.6 < damping_ratio(DEFAULT_KP, DEFAULT_KD, inertia) < 1.2, inertia


def test_the_labs_gains_read_in_joint_units_would_be_nearly_undamped():
    """Why the defaults are not the lab's P = 400, D = 4: the check above would fail for them."""
    knee, _ = joint_inertias()
    poles = closed_loop_poles(400.0, 4.0, knee)
    continuous = np.log(poles[np.abs(poles.imag) > 1e-12].astype(complex))[0] / 0.001
    assert -continuous.real / abs(continuous) < 0.2
    assert damping_ratio(400.0, 4.0, knee) < 0.2


def test_damping_mode_is_stable():
    for inertia in joint_inertias():
        poles = closed_loop_poles(0.0, DEFAULT_KD_DAMPING, inertia)
        assert np.max(np.abs(poles)) <= 1.0 + 1e-12
