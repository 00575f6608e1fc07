"""Damping mode: stale state, non-finite values, joints past the safety limits, driver faults; latched."""

import copy

import numpy as np
import pytest

from hzd_core.amber3m.synthetic import make_synthetic_amber_gait, synthetic_state
from hzd_core.control import ControllerConfig, GaitTracker, HzdController, Mode
from hzd_core.hardware import RobotState

CONTACT = np.array([True, False])


@pytest.fixture(scope="module")
def gait():
    return make_synthetic_amber_gait()


def make_controller(gait, **options):
    tracker = GaitTracker.from_gait(gait)
    return HzdController(tracker, ControllerConfig.for_tracker(tracker, kd_damping=10.0, **options))


def fresh(gait, now, *, q_change=None, dq_change=None, status=0):
    q, dq = synthetic_state(gait, 0.4)
    for index, value in (q_change or {}).items():
        q[index] = value
    for index, value in (dq_change or {}).items():
        dq[index] = value
    return RobotState(stamp=now, q=q, dq=dq, contact=CONTACT, status=status)


def walking(gait, **options):
    controller = make_controller(gait, **options)
    _, info = controller.update(fresh(gait, 0.0), 0.0)
    assert info.mode is Mode.WALKING
    return controller


def test_waits_with_zero_torque_until_the_first_state(gait):
    controller = make_controller(gait)
    torque, info = controller.update(None, 0.0)
    assert info.mode is Mode.WAITING
    np.testing.assert_array_equal(torque, np.zeros(4))
    assert np.all(np.isnan(info.position))


def test_stale_state_damps_and_stays_latched_until_reset(gait):
    controller = walking(gait)
    stale = fresh(gait, 0.0)
    torque, info = controller.update(stale, 0.006)          # 6 ms old, the limit is 5 ms
    assert info.mode is Mode.DAMPING and "stale" in info.reason
    np.testing.assert_array_equal(torque, np.zeros(4))      # no fresh velocity to damp

    # the state comes back: still damping (latched), now u = -kd_damping * dq
    state = fresh(gait, 0.010)
    torque, info = controller.update(state, 0.010)
    assert info.mode is Mode.DAMPING and "stale" in info.reason
    np.testing.assert_allclose(torque, -10.0 * state.dq[3:])
    assert np.any(torque != 0.0)

    controller.reset()
    _, info = controller.update(fresh(gait, 0.011), 0.011)
    assert info.mode is Mode.WALKING and info.reason == ""


def test_missing_state_while_walking_damps(gait):
    controller = walking(gait)
    _, info = controller.update(None, 0.001)
    assert info.mode is Mode.DAMPING and "no state" in info.reason


def test_nan_position_damps_and_nan_velocity_is_not_commanded(gait):
    controller = walking(gait)
    torque, info = controller.update(fresh(gait, 0.001, q_change={4: np.nan}), 0.001)
    assert info.mode is Mode.DAMPING and "non-finite" in info.reason
    assert np.all(np.isfinite(torque))

    controller = walking(gait)
    state = fresh(gait, 0.001, dq_change={5: np.inf})
    torque, info = controller.update(state, 0.001)
    assert info.mode is Mode.DAMPING
    expected = -10.0 * state.dq[3:]
    expected[2] = 0.0
    np.testing.assert_allclose(torque, expected)


def test_joint_past_its_safety_limit_damps_and_names_it(gait):
    controller = walking(gait)
    _, info = controller.update(fresh(gait, 0.001, q_change={6: 1.6}), 0.001)   # q_kneeL, limit 1.5
    assert info.mode is Mode.DAMPING
    assert "q_kneeL" in info.reason and "1.5" in info.reason

    controller = walking(gait)
    _, info = controller.update(fresh(gait, 0.001, q_change={2: -0.25}), 0.001)  # pitch, limit -0.2
    assert info.mode is Mode.DAMPING and "pitch" in info.reason


def test_limits_come_from_the_model_file(gait, tmp_path):
    model = (tmp_path / "robot.yaml")
    model.write_text("limits: {torque: 5.0}\nsafety: {q_knee: [0.0, 2.0]}\n")
    changed = copy.deepcopy(gait)
    changed.model_file = str(model)
    controller = make_controller(changed)
    assert controller.config.torque_limit.tolist() == [5.0] * 4
    torque, info = controller.update(fresh(changed, 0.0, q_change={2: -0.25, 6: 1.6}), 0.0)
    assert info.mode is Mode.WALKING          # no pitch limit in this model, knee limit 2.0
    assert np.max(np.abs(torque)) <= 5.0


def test_driver_status_damps(gait):
    controller = walking(gait)
    _, info = controller.update(fresh(gait, 0.001, status=0x4), 0.001)
    assert info.mode is Mode.DAMPING and "0x4" in info.reason


def test_wrong_state_size_damps(gait):
    controller = walking(gait)
    state = RobotState(stamp=0.001, q=np.zeros(5), dq=np.zeros(5), contact=CONTACT)
    torque, info = controller.update(state, 0.001)
    assert info.mode is Mode.DAMPING and "expected 7" in info.reason
    np.testing.assert_array_equal(torque, np.zeros(4))


def test_fault_reported_by_the_loop_damps(gait):
    controller = walking(gait)
    controller.fault("hardware read raised OSError")
    _, info = controller.update(fresh(gait, 0.001), 0.001)
    assert info.mode is Mode.DAMPING and "OSError" in info.reason


def test_stale_state_before_starting_only_waits(gait):
    controller = make_controller(gait)
    _, info = controller.update(fresh(gait, 0.0), 1.0)
    assert info.mode is Mode.WAITING and "stale" in info.reason
    _, info = controller.update(fresh(gait, 1.0), 1.0)
    assert info.mode is Mode.WALKING


@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_a_non_finite_torque_is_never_commanded_it_damps(gait, bad):
    """A tracker whose feed-forward went bad mid-table (a gait that slipped past the checks, or a bug)."""
    import dataclasses

    tracker = GaitTracker.from_gait(gait)
    feedforward = np.array(tracker.feedforward_torque)
    feedforward[:, 1] = bad
    feedforward.setflags(write=False)
    poisoned = dataclasses.replace(tracker, feedforward_torque=feedforward)
    controller = HzdController(poisoned, ControllerConfig.for_tracker(poisoned, kd_damping=10.0))
    torque, info = controller.update(fresh(gait, 0.0), 0.0)
    assert info.mode is Mode.DAMPING and "non-finite torque" in info.reason
    assert np.all(np.isfinite(torque)) and np.all(np.abs(torque) <= controller.config.torque_limit)
    torque, info = controller.update(fresh(gait, 0.001), 0.001)       # latched
    assert info.mode is Mode.DAMPING and np.all(np.isfinite(torque))
