"""MuJoCo and Pinocchio see the same exoskeleton (same numbers, same coordinates)."""

import mujoco
import numpy as np
import pinocchio as pin
import pytest

from hzd_core.atalante.model import build_model
from hzd_core.flat_foot.mujoco import FlatFootMujocoSim, build_flat_foot_mjcf
from hzd_core.human import random_subjects

CASES = [None] + random_subjects(2, seed=11)


def random_configurations(model, count, seed):
    rng = np.random.default_rng(seed)
    bounds = np.array([actuator.position for actuator in model.actuators])
    for _ in range(count):
        base = rng.uniform([-0.5, -0.5, 0.5, -0.4, -0.4, -np.pi], [0.5, 0.5, 1.2, 0.4, 0.4, np.pi])
        yield np.r_[base, rng.uniform(bounds[:, 0], bounds[:, 1])]


@pytest.fixture(scope="module", params=range(len(CASES)), ids=["empty", "subject0", "subject1"])
def pair(request):
    model = build_model(CASES[request.param])
    return model, FlatFootMujocoSim(model), model.pinocchio_model()


def test_total_mass_and_com_agree(pair):
    model, sim, pinocchio_model = pair
    data = pinocchio_model.createData()
    assert float(np.sum(sim.mjmodel.body_mass)) == pytest.approx(pin.computeTotalMass(pinocchio_model), rel=1e-12)
    assert float(np.sum(sim.mjmodel.body_mass)) == pytest.approx(model.total_mass, rel=1e-12)
    for q in random_configurations(model, 3, seed=1):
        sim.reset(q)
        np.testing.assert_allclose(sim.center_of_mass(), pin.centerOfMass(pinocchio_model, data, q), atol=1e-9)


def test_mass_matrices_agree_at_random_configurations(pair):
    model, sim, pinocchio_model = pair
    data = pinocchio_model.createData()
    for q in random_configurations(model, 5, seed=2):
        sim.reset(q)
        mujoco_mass = np.zeros((18, 18))
        mujoco.mj_fullM(sim.mjmodel, sim.data, mujoco_mass)
        upper = pin.crba(pinocchio_model, data, q)
        pinocchio_mass = np.triu(upper) + np.triu(upper, 1).T
        np.testing.assert_allclose(mujoco_mass, pinocchio_mass, atol=1e-6, rtol=0)
        assert np.abs(pinocchio_mass).max() > 1.0     # a real, non-trivial matrix


def test_qpos_is_the_model_configuration_and_sole_sites_match_the_frames(pair):
    model, sim, pinocchio_model = pair
    data = pinocchio_model.createData()
    assert [sim.mjmodel.joint(i).name for i in range(sim.mjmodel.njnt)] == list(model.coordinates)
    assert sim.mjmodel.nq == sim.mjmodel.nv == 18
    for q in random_configurations(model, 2, seed=3):
        sim.reset(q)
        pin.framesForwardKinematics(pinocchio_model, data, q)
        for points in model.contact_frames.values():
            for frame in points.values():
                np.testing.assert_allclose(sim.data.site(frame).xpos,
                                           data.oMf[pinocchio_model.getFrameId(frame)].translation, atol=1e-9)


def test_actuators_follow_the_model_torque_limits():
    model = build_model()
    sim = FlatFootMujocoSim(model)
    assert [sim.mjmodel.actuator(i).name for i in range(sim.mjmodel.nu)] == list(model.actuated)
    np.testing.assert_allclose(sim.mjmodel.actuator_ctrlrange[:, 1], model.actuator_array("torque"))
    np.testing.assert_allclose(sim.mjmodel.dof_armature[6:], model.actuator_array("armature"))


def test_standing_under_joint_pd_the_feet_carry_the_weight():
    """Flat feet on the floor: under PD to the standing posture it stays up and the soles carry m g."""
    model = build_model(random_subjects(1, seed=5)[0])
    sim = FlatFootMujocoSim(model)
    target = model.standing_configuration()[6:]
    for _ in range(1500):
        torque = 3000.0 * (target - sim.q[6:]) - 60.0 * sim.dq[6:]
        sim.step(np.clip(torque, -model.actuator_array("torque"), model.actuator_array("torque")))
    assert sim.center_of_mass()[2] > 0.7
    assert np.all(sim.foot_contacts())
    assert np.sum(sim.foot_normal_forces()) == pytest.approx(model.total_mass * model.gravity, rel=0.02)


def test_zero_torque_exoskeleton_collapses():
    """Without torque the exoskeleton cannot stand: the passive model has no hidden stiffness."""
    sim = FlatFootMujocoSim(build_model())
    start = sim.center_of_mass()[2]
    assert not sim.has_fallen()
    sim.step(np.zeros(12), steps=1500)
    assert sim.center_of_mass()[2] < start - 0.15
    sim.step(np.zeros(12), steps=1500)
    assert sim.has_fallen()                          # the paper's criterion: COM below 0.4 m
    assert sim.center_of_mass()[2] > 0.1             # ...lying on the floor, not sunk through it


def test_bad_timestep_is_refused():
    with pytest.raises(ValueError, match="timestep"):
        build_flat_foot_mjcf(build_model(), timestep=0.01)
