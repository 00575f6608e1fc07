"""The MuJoCo AMBER-3M against the model parameters, the CasADi/Pinocchio dynamics, and the terrain."""

import mujoco
import numpy as np
import pytest

from hzd_core.planar.mujoco import PlanarMujocoSim, build_planar_mjcf, load_planar_parameters
from hzd_core.sim.terrain import Terrain, parse_terrain

PARAMETERS = load_planar_parameters()
LEG_LENGTH = PARAMETERS["thigh"]["length"] + PARAMETERS["shin"]["length"]


@pytest.fixture(scope="module")
def sim():
    return PlanarMujocoSim()


def random_configurations(count=6, seed=7):
    rng = np.random.default_rng(seed)
    for _ in range(count):
        yield np.concatenate([rng.uniform(-0.5, 0.5, 2), rng.uniform(-0.3, 0.3, 1), rng.uniform(-1.0, 1.0, 4)])


# ---------------------------------------------------------------- the model's numbers
def test_coordinates_mass_and_armature(sim):
    assert sim.coordinate_names == ["x", "z", "pitch", "q_hipR", "q_kneeR", "q_hipL", "q_kneeL"]
    assert sim.total_mass() == pytest.approx(21.556, abs=1e-3)
    reflected = 91.4286**2 * 5.1e-5
    np.testing.assert_allclose(sim.model.dof_armature, [0, 0, 0] + [reflected] * 4, rtol=1e-9)
    np.testing.assert_allclose(sim.model.actuator_ctrlrange, [[-60.0, 60.0]] * 4)
    assert 0.6 <= sim.model.geom_friction[sim._foot_geoms[0]][0] <= 1.0


def test_standing_straight_height(sim):
    sim.reset(np.zeros(7))
    feet = sim.foot_positions()
    np.testing.assert_allclose(feet, [[0.0, -0.8731], [0.0, -0.8731]], atol=1e-12)
    standing = sim.standing_configuration()
    assert standing[1] == pytest.approx(0.8731)
    sim.reset(standing)
    # The sphere's lowest point is the model's foot point when the shin is vertical.
    foot_geom_bottom = sim.data.geom_xpos[sim._foot_geoms[0]][2] - sim.model.geom_size[sim._foot_geoms[0]][0]
    assert foot_geom_bottom == pytest.approx(0.0, abs=1e-12)


def test_mass_matrix_matches_pinocchio_crba(sim):
    pin = pytest.importorskip("pinocchio")
    amber = pytest.importorskip("hzd_core.planar.model")
    pin_model, index = amber.pinocchio_model()
    pin_data = pin_model.createData()
    for q in random_configurations():
        q_pin = np.zeros(pin_model.nq)
        q_pin[index] = q
        upper = pin.crba(pin_model, pin_data, q_pin)
        full = np.triu(upper) + np.triu(upper, 1).T
        np.testing.assert_allclose(sim.mass_matrix(q), full[np.ix_(index, index)], atol=1e-6)


def test_dynamics_and_feet_match_the_casadi_model(sim):
    amber = pytest.importorskip("hzd_core.planar.model")
    model = amber.amber_model()
    rng = np.random.default_rng(11)
    data = mujoco.MjData(sim.model)
    for q in random_configurations(seed=12):
        dq = rng.uniform(-2.0, 2.0, 7)
        data.qpos[:], data.qvel[:] = q, dq
        mujoco.mj_forward(sim.model, data)
        np.testing.assert_allclose(sim.mass_matrix(q), np.array(model.mass_matrix(q)), atol=1e-6)
        np.testing.assert_allclose(data.qfrc_bias, np.array(model.bias(q, dq)).ravel(), atol=1e-6)
        right, left = (data.site_xpos[site][[0, 2]] for site in sim._foot_sites)
        np.testing.assert_allclose(right, np.array(model.stance_foot(q)).ravel(), atol=1e-9)
        np.testing.assert_allclose(left, np.array(model.swing_foot(q)).ravel(), atol=1e-9)


# ---------------------------------------------------------------- behaviour
def two_foot_stance(sim) -> np.ndarray:
    """Feet apart, both on the ground: the left hip solved so the feet are at equal height."""
    q = np.array([0.0, 0.0, 0.0, 0.25, 0.2, 0.0, 0.2])
    candidates = np.linspace(-0.6, 0.0, 6001)
    heights = []
    for hip_left in candidates:
        q[5] = hip_left
        sim.reset(q)
        feet = sim.foot_positions()
        heights.append(abs(feet[0, 1] - feet[1, 1]))
    q[5] = candidates[int(np.argmin(heights))]
    return sim.place_on_ground(q)


def test_robot_stands_on_both_feet_under_joint_pd():
    sim = PlanarMujocoSim()
    target = two_foot_stance(sim)
    start = target.copy()
    start[1] += 0.01                     # dropped from 1 cm
    sim.reset(start)
    assert not sim.foot_contacts().any()
    for _ in range(1500):                # 1.5 s at 1 kHz, two physics steps each
        q, dq, _ = sim.state()
        sim.step(800.0 * (target[3:] - q[3:]) - 20.0 * dq[3:], n=2)
    q, dq, contact = sim.state()
    assert sim.time == pytest.approx(1.5)
    assert contact.tolist() == [True, True]
    assert q[1] == pytest.approx(target[1], abs=0.003)    # standing height, less a millimetre of contact
    assert abs(q[0]) < 0.01 and abs(q[2]) < 0.02
    assert np.abs(dq).max() < 0.01


def test_free_fall_and_torque_limit():
    sim = PlanarMujocoSim()
    q = sim.standing_configuration()
    q[1] += 1.0
    sim.reset(q)
    sim.step([1000.0, -1000.0, 5.0, 0.0], n=100)
    np.testing.assert_allclose(sim.data.actuator_force, [60.0, -60.0, 5.0, 0.0])
    # Free fall of the whole robot for 0.05 s (joints move, the total vertical momentum does not care).
    assert not sim.foot_contacts().any()
    com_z = np.sum(sim.model.body_mass * sim.data.xipos[:, 2]) / sim.total_mass()
    start = mujoco.MjData(sim.model)
    start.qpos[:] = q
    mujoco.mj_forward(sim.model, start)
    com_z0 = np.sum(sim.model.body_mass * start.xipos[:, 2]) / sim.total_mass()
    assert com_z - com_z0 == pytest.approx(-0.5 * 9.81 * sim.time**2, rel=0.02)


@pytest.mark.parametrize("terrain", ["flat", "rough:0.02:2@-1"])
def test_a_fallen_robot_lies_on_the_ground_not_under_it(terrain):
    """Upside down, the torso 5 cm above the ground: it must land on the torso, not fall through."""
    sim = PlanarMujocoSim(terrain=terrain)
    sim.reset([0.0, 0.415 + 0.05, np.pi, 0.0, 0.1, 0.0, 0.1])
    for _ in range(1000):
        sim.step(np.zeros(4), n=2)                    # limp for 1 s
    com_z = np.sum(sim.model.body_mass * sim.data.xipos[:, 2]) / sim.total_mass()
    assert com_z > 0.02                               # through the ground it would be 4.9 m lower
    assert sim.state()[0][1] > -0.05                  # the hip too: it topples over onto the ground at most


def test_bad_inputs_are_refused(sim):
    with pytest.raises(ValueError, match="7 entries"):
        sim.reset(np.zeros(6))
    with pytest.raises(ValueError, match="finite"):
        sim.step([np.nan, 0, 0, 0])
    with pytest.raises(ValueError, match="4 entries"):
        sim.step([0, 0, 0])
    with pytest.raises(ValueError):
        PlanarMujocoSim(timestep=0.01)


# ---------------------------------------------------------------- terrain
def ground_height_by_ray(model, data, x: float) -> float:
    """Cast a ray straight down at x onto the ground geoms (group 0) only."""
    geom = np.zeros(1, dtype=np.int32)
    distance = mujoco.mj_ray(model, data, np.array([x, 0.0, 2.0]), np.array([0.0, 0.0, -1.0]),
                             np.array([1, 0, 0, 0, 0, 0], dtype=np.uint8), 1, -1, geom)
    assert distance >= 0, f"no ground under x = {x}"
    return 2.0 - distance


@pytest.mark.parametrize("spec", ["flat", "slope:1", "slope:-3@1.0", "step:0.02@0.8", "step:-0.05@0.8",
                                  "rough:0.02:3", "rough:0.03:4@0.2"])
def test_mujoco_ground_is_the_terrain_profile(spec):
    sim = PlanarMujocoSim(terrain=spec)
    terrain = sim.terrain
    # Random x (not a grid, which would land on the knots) plus points right beside every joint.
    knots = np.array([segment.x0 for segment in terrain.segments[1:]])
    xs = np.concatenate([np.random.default_rng(1).uniform(-2.0, 6.0, 400), knots - 1e-4, knots + 1e-4])
    for x in xs[(xs > -2.0) & (xs < 6.0)]:
        assert ground_height_by_ray(sim.model, sim.data, x) == pytest.approx(terrain.height(x), abs=1e-6), (spec, x)


def test_terrain_profiles():
    assert Terrain.flat().height(3.0) == 0.0
    slope = parse_terrain("slope:2")
    assert slope.height(0.4) == 0.0
    assert slope.height(1.5) == pytest.approx(np.tan(np.radians(2.0)) * 1.0)
    assert parse_terrain("slope:-2").height(1.5) == pytest.approx(-np.tan(np.radians(2.0)))
    step = parse_terrain("step:0.02@1.0")
    assert step.height(0.99) == 0.0 and step.height(1.01) == 0.02 and step.height(1.0) == 0.02
    rough = parse_terrain("rough:0.02:5")
    assert rough.height(0.3) == 0.0
    heights = [rough.height(x) for x in np.linspace(0.5, 20.0, 500)]
    assert max(np.abs(heights)) <= 0.02 and np.std(heights) > 0.005
    assert rough == parse_terrain("rough:0.02:5")
    assert rough != parse_terrain("rough:0.02:6")


@pytest.mark.parametrize("spec", ["", "hills", "slope", "slope:abc", "step:0.02", "rough:0.02", "flat@2",
                                  "slope:60", "step:0.02@100", "rough:-0.1:1"])
def test_bad_terrain_specs_say_what_is_wrong(spec):
    with pytest.raises(ValueError, match="terrain"):
        parse_terrain(spec)


def test_terrain_outside_its_extent_is_an_error():
    with pytest.raises(ValueError, match="outside"):
        Terrain.flat().height(1000.0)


def test_mjcf_is_generated_from_the_yaml():
    text = build_planar_mjcf(PARAMETERS, terrain="step:0.02@1.0")
    assert 'joint name="q_kneeL"' in text and 'mass="13.0"' in text
    assert text.count('name="ground_') == 2
