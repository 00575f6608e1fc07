"""The PD + feed-forward law, torque saturation and the leg relabelling, against hand computation."""

import numpy as np
import pytest

from hzd_core.amber3m.synthetic import make_synthetic_amber_gait, synthetic_state
from hzd_core.bezier import bezier_derivatives
from hzd_core.control import ControllerConfig, GaitTracker, HzdController, Mode
from hzd_core.hardware import RobotState

RIGHT_ON_GROUND = np.array([True, False])
LEFT_ON_GROUND = np.array([False, True])


@pytest.fixture(scope="module")
def gait():
    return make_synthetic_amber_gait()


def make_controller(gait, **options):
    tracker = GaitTracker.from_gait(gait)
    options.setdefault("startup_blend_time", 0.0)   # no start-up blend: the plain law
    return HzdController(tracker, ControllerConfig.for_tracker(tracker, **options))


def perturbed_state(gait, tau):
    q, dq = synthetic_state(gait, tau)
    q[3:] += [0.02, -0.01, 0.03, -0.015]
    dq[3:] += [0.1, 0.2, -0.3, 0.05]
    return q, dq


def test_pd_by_hand(gait):
    controller = make_controller(gait, kp=[300.0, 200.0, 100.0, 50.0], kd=[10.0, 8.0, 6.0, 4.0], feedforward=False)
    q, dq = perturbed_state(gait, 0.4)
    torque, info = controller.update(RobotState(stamp=1.0, q=q, dq=dq, contact=RIGHT_ON_GROUND), 1.0)

    tau = gait.phase_of(q)
    thigh, shin = 0.4064, 0.4667
    dtau = (thigh * (dq[2] + dq[3]) + shin * (dq[2] + dq[3] + dq[4])) / 0.43
    position, slope = bezier_derivatives(gait.alpha, tau, 1)[:2]
    expected = np.array([300.0, 200.0, 100.0, 50.0]) * (position - q[3:]) + np.array([10.0, 8.0, 6.0, 4.0]) * (
        slope * dtau - dq[3:]
    )
    assert info.mode is Mode.WALKING
    assert info.tau == pytest.approx(tau)
    np.testing.assert_allclose(torque, expected, atol=1e-9)
    np.testing.assert_allclose(info.position, position, atol=1e-12)
    np.testing.assert_allclose(info.velocity, slope * dtau, atol=1e-12)


def test_feedforward_adds_the_gaits_torque(gait):
    q, dq = perturbed_state(gait, 0.4)
    state = RobotState(stamp=1.0, q=q, dq=dq, contact=RIGHT_ON_GROUND)
    with_ff = make_controller(gait, feedforward=True).update(state, 1.0)[0]
    without = make_controller(gait, feedforward=False).update(state, 1.0)[0]
    tracker = GaitTracker.from_gait(gait)
    np.testing.assert_allclose(with_ff - without, tracker.feedforward(gait.phase_of(q)), atol=1e-9)
    assert np.any(np.abs(with_ff - without) > 1.0)


def test_torque_saturates_at_the_models_limit(gait):
    q, dq = synthetic_state(gait, 0.5)
    q[5] += 0.4          # swing leg (not in the phase): 0.4 rad * 400 N m/rad = 160 N m > 60 N m
    q[6] -= 0.4
    torque, _ = make_controller(gait, feedforward=False).update(RobotState(1.0, q, dq, RIGHT_ON_GROUND), 1.0)
    assert torque[2] == pytest.approx(-60.0)
    assert torque[3] == pytest.approx(60.0)
    assert np.all(np.abs(torque[:2]) < 60.0)


def test_left_stance_maps_through_the_relabelling(gait):
    """The same posture with the legs swapped gives the same torques on the swapped joints."""
    q, dq = perturbed_state(gait, 0.35)
    right = make_controller(gait, initial_stance="auto")
    left = make_controller(gait, initial_stance="auto")
    torque_right, info_right = right.update(RobotState(1.0, q, dq, RIGHT_ON_GROUND), 1.0)
    q_left, dq_left = gait.relabel @ q, gait.relabel @ dq
    torque_left, info_left = left.update(RobotState(1.0, q_left, dq_left, LEFT_ON_GROUND), 1.0)

    assert info_right.stance_foot == "right_foot" and info_left.stance_foot == "left_foot"
    swap = gait.relabel[3:, 3:]
    np.testing.assert_allclose(torque_left, swap @ torque_right, atol=1e-9)
    np.testing.assert_allclose(info_left.position, swap @ info_right.position, atol=1e-12)
    assert info_left.tau == pytest.approx(info_right.tau)
    # the left-stance torque is not the right-stance one: the mapping matters
    assert np.max(np.abs(torque_left - torque_right)) > 1.0


def test_startup_blend_begins_at_the_measured_pose(gait):
    q, dq = perturbed_state(gait, 0.3)
    controller = make_controller(gait, startup_blend_time=0.5)
    _, info = controller.update(RobotState(1.0, q, dq, RIGHT_ON_GROUND), 1.0)
    np.testing.assert_allclose(info.position, q[3:], atol=1e-12)
    np.testing.assert_allclose(info.velocity, dq[3:], atol=1e-9)
    # after the blend time the command is the gait again
    _, info = controller.update(RobotState(1.6, q, dq, RIGHT_ON_GROUND), 1.6)
    np.testing.assert_allclose(info.position, bezier_derivatives(gait.alpha, gait.phase_of(q), 0)[0], atol=1e-12)
    assert controller.data.offset is None


def test_gains_must_match_the_joint_count(gait):
    tracker = GaitTracker.from_gait(gait)
    with pytest.raises(ValueError, match="one value or 4"):
        ControllerConfig.for_tracker(tracker, kp=[1.0, 2.0])
    with pytest.raises(ValueError, match="non-negative"):
        ControllerConfig.for_tracker(tracker, kd=-1.0)


def test_initial_stance_can_be_forced(gait):
    q, dq = perturbed_state(gait, 0.35)
    both_down = np.array([True, True])
    left = make_controller(gait, initial_stance="left")
    _, info = left.update(RobotState(1.0, gait.relabel @ q, gait.relabel @ dq, both_down), 1.0)
    assert info.stance_foot == "left_foot" and info.tau == pytest.approx(gait.phase_of(q))
    auto = make_controller(gait)                       # both feet down: the gait's stance foot
    assert auto.update(RobotState(1.0, q, dq, both_down), 1.0)[1].stance_foot == "right_foot"
