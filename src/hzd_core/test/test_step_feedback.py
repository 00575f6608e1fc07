"""The controller's event-based update of the outputs (:mod:`hzd_core.control.step_feedback`): the offsets are
measured once a step at the feedback's phase, grow from nothing there to their full value at the footstrike, are
clipped, and leave the commanded outputs unchanged where the state is the reference."""

from pathlib import Path

import numpy as np
import pytest

from hzd_core.control import ControllerConfig, GaitTracker, HzdController
from hzd_core.control.step_feedback import StepFeedback, smoothstep
from hzd_core.gait import Gait
from hzd_core.hardware import RobotState
from hzd_core.native.controller import NativeController

# a time-phase gait (the exoskeleton's): its phase runs on the clock while the test holds the state
GAIT = Path(__file__).resolve().parents[3] / "docs" / "results" / "atalante" / "gaits" / \
    "atalante_subject1_w1_1_w2_0.001.yaml"


@pytest.fixture(scope="module")
def tracker():
    return GaitTracker.from_gait(Gait.load(GAIT))


def test_the_share_grows_smoothly_from_the_measurement_to_the_footstrike():
    feedback = StepFeedback((0,), np.zeros(1), np.ones((1, 1)), phase=0.2)
    assert feedback.share(0.1) == (0.0, 0.0) and feedback.share(0.2) == (0.0, 0.0)
    assert feedback.share(1.0) == (1.0, 0.0)
    value, slope = feedback.share(0.6)
    assert value == pytest.approx(0.5) and slope == pytest.approx(1.5 / 0.8)
    # its slope is the derivative of its value
    h = 1e-6
    assert (feedback.share(0.4 + h)[0] - feedback.share(0.4 - h)[0]) / (2 * h) == pytest.approx(feedback.share(0.4)[1])
    assert smoothstep(-1.0) == (0.0, 0.0) and smoothstep(2.0) == (1.0, 0.0)


def test_offsets_are_the_gain_times_the_error_clipped():
    feedback = StepFeedback((1, 3), np.array([0.5, -1.0]), np.array([[2.0, 0.0], [0.0, -1.0]]), limit=0.3)
    q, dq = np.array([0.0, 0.6]), np.array([0.0, -1.2])
    assert feedback.offsets(q, dq) == pytest.approx([0.2, 0.2])
    assert feedback.offsets(np.array([0.0, 2.0]), dq) == pytest.approx([0.3, 0.2])     # clipped at the limit


@pytest.mark.parametrize(("measured", "reference", "gain", "phase"), [
    ((0, 1), np.zeros(1), np.zeros((2, 2)), 0.1),
    ((0,), np.zeros(1), np.full((2, 1), np.nan), 0.1),
    ((0,), np.zeros(1), np.zeros((2, 1)), 1.0),
], ids=["sizes", "not finite", "phase"])
def test_a_feedback_that_cannot_be_is_refused(measured, reference, gain, phase):
    with pytest.raises(ValueError):
        StepFeedback(measured, reference, gain, phase=phase)


def _walk_one_step(tracker, feedback):
    """Commanded joint positions over one step from the gait's post-impact state, the state held fixed."""
    config = ControllerConfig.for_tracker(tracker, torque_limit=1e4, model={}, startup_blend_time=0.0,
                                          step_feedback=feedback)
    controller = HzdController(tracker, config)
    gait = tracker.gait
    q, dq = np.asarray(gait.post_impact_q, dtype=float), np.asarray(gait.post_impact_dq, dtype=float)
    commands, phases = [], []
    for k in range(40):                       # up to tau = 0.975: no footstrike
        now = k * 0.025 * tracker.step_duration
        _, info = controller.update(RobotState(q=q, dq=dq, contact=np.array([True, False]), stamp=now), now)
        commands.append(info.position)
        phases.append(info.tau)
    return np.array(commands), np.array(phases), controller


def test_the_controller_adds_the_offsets_over_the_step(tracker):
    m = tracker.joint_count
    q0 = np.asarray(tracker.gait.post_impact_q, dtype=float)
    reference = np.array([q0[2] - 0.1])                   # the measured coordinate is 0.1 above it
    gain = np.zeros((m, 1))
    gain[0] = 1.0
    nominal, phases, _ = _walk_one_step(tracker, StepFeedback((2,), np.array([q0[2]]), gain, phase=0.25))
    corrected, _, controller = _walk_one_step(tracker, StepFeedback((2,), reference, gain, phase=0.25))
    assert controller.data.step_offset == pytest.approx(np.eye(m)[0] * 0.1)
    difference = corrected - nominal
    assert np.abs(difference[:, 1:]).max() < 1e-12                      # only the first joint moves
    for row, tau in zip(difference, phases, strict=True):
        if tau <= 1.0:
            assert row[0] == pytest.approx(0.1 * smoothstep((tau - 0.25) / 0.75)[0], abs=1e-12)


def test_the_compiled_controller_refuses_a_step_feedback_it_does_not_implement(tracker):
    feedback = StepFeedback((0,), np.zeros(1), np.zeros((tracker.joint_count, 1)))
    config = ControllerConfig.for_tracker(tracker, torque_limit=1e4, model={}, step_feedback=feedback)
    with pytest.raises(ValueError, match="no step feedback"):
        NativeController(tracker, config)
