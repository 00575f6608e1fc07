"""GaitTracker: phase, Bezier outputs and feed-forward against hand computation."""

import copy
from math import comb

import numpy as np
import pytest

from hzd_core.amber3m.synthetic import amber_relabel, make_synthetic_amber_gait
from hzd_core.bezier import bezier, bezier_derivatives
from hzd_core.control import GaitTracker
from hzd_core.gait import Gait


@pytest.fixture(scope="module")
def gait():
    return make_synthetic_amber_gait()


def test_desired_outputs_match_the_bezier_contract(gait):
    tracker = GaitTracker.from_gait(gait)
    for tau in (0.0, 0.13, 0.5, 0.77, 1.0):
        position, slope = tracker.desired(tau)
        expected_position, expected_slope = bezier_derivatives(gait.alpha, tau, 1)[:2]
        np.testing.assert_allclose(position, expected_position, atol=1e-12)
        np.testing.assert_allclose(slope, expected_slope, atol=1e-10)


def test_desired_output_by_hand_for_one_joint(gait):
    tracker = GaitTracker.from_gait(gait)
    tau = 0.3
    knee = gait.alpha[3]   # swing knee row
    by_hand = sum(knee[j] * comb(5, j) * tau**j * (1 - tau) ** (5 - j) for j in range(6))
    slope_by_hand = sum(5 * (knee[j + 1] - knee[j]) * comb(4, j) * tau**j * (1 - tau) ** (4 - j) for j in range(5))
    position, slope = tracker.desired(tau)
    assert position[3] == pytest.approx(by_hand, abs=1e-12)
    assert slope[3] == pytest.approx(slope_by_hand, abs=1e-10)


def test_outputs_are_reordered_to_the_actuated_order(gait):
    shuffled = copy.deepcopy(gait)
    order = [2, 0, 3, 1]
    shuffled.outputs = [gait.outputs[i] for i in order]
    shuffled.alpha = gait.alpha[order]
    tracker = GaitTracker.from_gait(shuffled)
    np.testing.assert_allclose(tracker.desired(0.4)[0], bezier(gait.alpha, 0.4), atol=1e-12)


def test_state_linear_phase_by_hand(gait):
    tracker = GaitTracker.from_gait(gait)
    q = np.array([0.3, 0.84, 0.04, -0.2, 0.25, 0.1, 0.6])
    dq = np.array([0.6, 0.0, 0.1, 0.9, -0.2, -1.0, 2.0])
    thigh, shin = 0.4064, 0.4667
    hip = thigh * (q[2] + q[3]) + shin * (q[2] + q[3] + q[4])
    hip_rate = thigh * (dq[2] + dq[3]) + shin * (dq[2] + dq[3] + dq[4])
    tau, dtau = tracker.phase(q, dq, 123.0)
    assert tau == pytest.approx((hip + 0.244) / (0.186 + 0.244), abs=1e-12)
    assert dtau == pytest.approx(hip_rate / 0.43, abs=1e-12)
    assert tau == pytest.approx(gait.phase_of(q), abs=1e-12)


def test_time_phase(gait):
    timed = copy.deepcopy(gait)
    timed.phase = {"type": "time"}
    tracker = GaitTracker.from_gait(timed)
    tau, dtau = tracker.phase(np.zeros(7), np.zeros(7), 0.2)
    assert tau == pytest.approx(0.2 / gait.step_duration)
    assert dtau == pytest.approx(1.0 / gait.step_duration)


def test_feedforward_interpolates_between_nodes(gait):
    tracker = GaitTracker.from_gait(gait)
    u = gait.trajectory["u"]
    node_phase = np.linspace(0.0, 1.0, len(u))
    middle = 0.5 * (node_phase[3] + node_phase[4])
    np.testing.assert_allclose(tracker.feedforward(middle), 0.5 * (u[3] + u[4]), atol=1e-12)
    np.testing.assert_allclose(tracker.feedforward(-0.2), u[0])
    np.testing.assert_allclose(tracker.feedforward(1.3), u[-1])


def test_coordinate_major_trajectory_is_accepted(gait):
    transposed = copy.deepcopy(gait)
    transposed.trajectory = {key: (value.T if value.ndim == 2 else value) for key, value in gait.trajectory.items()}
    a, b = GaitTracker.from_gait(gait), GaitTracker.from_gait(transposed)
    np.testing.assert_allclose(a.feedforward(0.37), b.feedforward(0.37))


def test_gait_without_torque_has_zero_feedforward(gait):
    bare = copy.deepcopy(gait)
    bare.trajectory = {}
    np.testing.assert_array_equal(GaitTracker.from_gait(bare).feedforward(0.5), np.zeros(4))


def test_tracker_is_immutable(gait):
    tracker = GaitTracker.from_gait(gait)
    with pytest.raises(ValueError):
        tracker.polynomial[0, 0] = 1.0
    with pytest.raises(AttributeError):
        tracker.step_duration = 1.0


def test_refuses_a_relabel_that_mixes_joints_and_base(gait):
    mixed = amber_relabel()
    mixed[2, 3] = 1.0
    data = gait.to_dict()
    data["relabel"] = mixed.tolist()
    with pytest.raises(ValueError, match="actuated joints onto actuated"):
        GaitTracker.from_gait(Gait.from_dict(data))


def test_refuses_outputs_that_are_not_the_joints(gait):
    other = copy.deepcopy(gait)
    other.outputs = ["q_hipR", "q_kneeR", "q_hipL", "pitch"]
    with pytest.raises(ValueError, match="joint-angle outputs"):
        GaitTracker.from_gait(other)


def test_synthetic_gait_is_periodic_through_the_relabelling(gait):
    tracker = GaitTracker.from_gait(gait)
    np.testing.assert_allclose(tracker.desired(0.0)[0], tracker.relabel_joints @ tracker.desired(1.0)[0], atol=1e-12)


def test_torque_of_the_wrong_size_is_refused(gait):
    wrong = copy.deepcopy(gait)
    wrong.trajectory = dict(gait.trajectory, u=np.zeros((len(gait.trajectory["t"]), 3)))
    with pytest.raises(ValueError, match="trajectory u has shape"):
        GaitTracker.from_gait(wrong)
