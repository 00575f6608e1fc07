"""The compiled controller (hzd_core.native, controller.c) against the Python HzdController, tick by tick.

Both are fed the same states: the Python controller walks the robot in MuJoCo, and the compiled one
must decide the same thing at every tick (mode, reason, phase, footstrikes, stance foot, commanded
outputs and torque) through footstrikes, a gait switch, the output blend, and every safety rule.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from support import committed_file

from hzd_core import native
from hzd_core.amber3m.synthetic import make_synthetic_amber_gait, synthetic_state
from hzd_core.control import ControllerConfig, GaitTracker, HzdController, Mode
from hzd_core.gait import Gait
from hzd_core.hardware import RobotState

AVAILABLE, WHY = native.available()
pytestmark = pytest.mark.skipif(not AVAILABLE, reason=f"compiled tick unavailable: {WHY}")

if AVAILABLE:
    from hzd_core.native.controller import NativeController

TOLERANCE = 1e-9     # the same arithmetic in another summation order (numpy's BLAS dot products)


def assert_same_tick(python, compiled, where=""):
    (torque_p, info_p), (torque_c, info_c) = python, compiled
    assert info_c.mode is info_p.mode, (where, info_p.reason, info_c.reason)
    assert info_c.reason == info_p.reason, where
    assert info_c.steps == info_p.steps and info_c.impact == info_p.impact, where
    assert info_c.stance_foot == info_p.stance_foot, where
    assert (math.isnan(info_c.tau) and math.isnan(info_p.tau)) or abs(info_c.tau - info_p.tau) < TOLERANCE, where
    np.testing.assert_allclose(torque_c, torque_p, rtol=TOLERANCE, atol=TOLERANCE, err_msg=where)
    np.testing.assert_allclose(info_c.position, info_p.position, rtol=TOLERANCE, atol=TOLERANCE, err_msg=where)
    np.testing.assert_allclose(info_c.velocity, info_p.velocity, rtol=TOLERANCE, atol=TOLERANCE, err_msg=where)


class Twin:
    """Both controllers, one ``update``: compares every tick and returns the Python one's result."""

    def __init__(self, tracker, config):
        self.python = HzdController(tracker, config)
        self.compiled = NativeController(tracker, config)
        self.ticks = 0

    def update(self, state, now):
        expected = self.python.update(state, now)
        assert_same_tick(expected, self.compiled.update(state, now), f"tick {self.ticks}")
        self.ticks += 1
        return expected

    def each(self, method, *args):
        getattr(self.python, method)(*args)
        getattr(self.compiled, method)(*args)


def walk(twin, engine, ticks, *, on_tick=None):
    infos = []
    for tick in range(ticks):
        now = engine.time
        q, dq, contact = engine.state()
        torque, info = twin.update(RobotState(stamp=now, q=q, dq=dq, contact=contact), now)
        infos.append(info)
        if on_tick is not None:
            on_tick(tick, twin)
        engine.advance(torque)
    return infos


def shipped_gait(name):
    from pathlib import Path

    root = Path(__file__).resolve().parents[3]
    return Gait.load(committed_file(root / "docs" / "results" / name))


@pytest.mark.parametrize("reference", ["actual", "command"])
def test_walking_amber_with_a_gait_switch_decides_as_the_python_controller(reference):
    pytest.importorskip("mujoco")
    from hzd_core.evaluation.engines import make_engine

    gait = shipped_gait("gaits/amber3m_w1_1_w2_1.yaml")
    other = GaitTracker.from_gait(shipped_gait("gaits/amber3m_w1_1_w2_0.yaml"))
    tracker = GaitTracker.from_gait(gait)
    twin = Twin(tracker, ControllerConfig.for_tracker(tracker, filter_reference=reference))
    engine = make_engine("mujoco", gait, "flat")

    def switch_after_the_second_step(tick, twin):
        if twin.python.data.steps == 2 and twin.python.pending_gait is None and twin.python.data.gait_switches == 0:
            twin.each("request_gait", other)
            assert twin.compiled.pending_gait is other

    infos = walk(twin, engine, 3000, on_tick=switch_after_the_second_step)
    assert sum(info.impact for info in infos) >= 5
    assert twin.compiled.data.gait_switches == twin.python.data.gait_switches == 1
    assert twin.compiled.tracker is other
    assert {info.stance_foot for info in infos} == {"right_foot", "left_foot"}
    assert all(info.mode is Mode.WALKING for info in infos[1:])


def test_walking_the_exoskeleton_decides_as_the_python_controller():
    pytest.importorskip("mujoco")
    from hzd_core.evaluation.engines import make_engine
    from hzd_core.robots import robot

    gait = shipped_gait("atalante/gaits/atalante_subject0_w1_1_w2_0.001.yaml")
    tracker = GaitTracker.from_gait(gait)
    options = robot(gait.robot).evaluation_defaults(gait)
    options["foot_order"] = ("right_sole", "left_sole")
    twin = Twin(tracker, ControllerConfig.for_tracker(tracker, **options))
    infos = walk(twin, make_engine("mujoco", gait, "flat"), 2500)
    assert sum(info.impact for info in infos) >= 2
    assert twin.compiled.data.mode is twin.python.data.mode


def synthetic_twin(**options):
    gait = make_synthetic_amber_gait()
    tracker = GaitTracker.from_gait(gait)
    return gait, Twin(tracker, ControllerConfig.for_tracker(tracker, **options))


def state_at(gait, phase, stamp, **changes):
    q, dq = synthetic_state(gait, phase)
    state = RobotState(stamp=stamp, q=np.array(q, dtype=float), dq=np.array(dq, dtype=float),
                       contact=np.array([True, False]))
    for name, value in changes.items():
        setattr(state, name, value)
    return state


@pytest.mark.parametrize("problem", ["nan_q", "inf_dq", "status", "safety", "stale"])
def test_every_safety_rule_damps_with_the_same_reason(problem):
    gait, twin = synthetic_twin()
    twin.update(state_at(gait, 0.2, 0.0), 0.0)          # walking
    state = state_at(gait, 0.21, 0.001)
    if problem == "nan_q":
        state.q[3] = math.nan
    elif problem == "inf_dq":
        state.dq[4] = math.inf
    elif problem == "status":
        state.status = 0x4
    elif problem == "safety":
        state.q[4] = 3.0                                # the knee far outside its range
    now = 0.5 if problem == "stale" else 0.001
    _, info = twin.update(state, now)
    assert info.mode is Mode.DAMPING, info.reason
    # latched: damping from a fresh state, then a reset walks again
    twin.update(state_at(gait, 0.22, now + 0.001, dq=np.full(7, 0.3)), now + 0.001)
    twin.each("reset")
    _, info = twin.update(state_at(gait, 0.23, now + 0.002), now + 0.002)
    assert info.mode is Mode.WALKING


def test_waiting_for_a_state_and_a_reported_fault_match():
    gait, twin = synthetic_twin(initial_stance="auto")
    _, info = twin.update(None, 0.0)
    assert info.mode is Mode.WAITING and info.reason == "no state from the hardware"
    twin.update(state_at(gait, 0.3, -1.0), 0.0)                          # stale before walking: waits
    left_down = state_at(gait, 0.3, 0.01, contact=np.array([False, True]))
    _, info = twin.update(left_down, 0.01)                               # auto: the left foot is the stance foot
    assert info.mode is Mode.WALKING and info.stance_foot == "left_foot"
    twin.each("fault", "control tick raised OSError: test")
    _, info = twin.update(state_at(gait, 0.31, 0.011), 0.011)
    assert info.mode is Mode.DAMPING and info.reason == "control tick raised OSError: test"


def test_a_non_finite_gait_output_is_never_a_torque():
    gait, twin = synthetic_twin()
    tracker = twin.python.tracker
    broken = GaitTracker(**{**tracker.__dict__, "feedforward_torque": np.full_like(tracker.feedforward_torque, np.nan)})
    twin.python.data.tracker = broken
    twin.compiled = NativeController(broken, twin.python.config)
    torque, info = twin.update(state_at(gait, 0.4, 0.0), 0.0)
    assert info.mode is Mode.DAMPING and info.reason.startswith("non-finite torque at phase")
    assert np.isfinite(torque).all()


def test_gains_change_at_run_time():
    """New gains set on a running pair change both ticks' torque by exactly the new PD term, against a pair
    that keeps the old gains. The pairs start on the gait (no start-up blend) and are then held off it, so
    the position error is not zero."""
    gait, twin = synthetic_twin()
    _, unchanged = synthetic_twin()
    joints = twin.python._joints

    def off_gait(k):
        state = state_at(gait, 0.2 + 0.01 * k, 0.001 * k)
        state.q[joints] += 0.02
        return state

    for pair in (twin, unchanged):
        pair.update(state_at(gait, 0.2, 0.0), 0.0)
    old_kp, new_kp = twin.python.config.kp, np.full(4, 350.0)
    stiffer = dataclasses.replace(twin.python.config, kp=new_kp)
    twin.python.config = stiffer
    twin.compiled.config = stiffer
    for k in range(1, 20):
        state = off_gait(k)
        torque, info = twin.update(state, 0.001 * k)          # the compiled tick compared on every tick
        before, _ = unchanged.update(state, 0.001 * k)
        expected = (new_kp - old_kp) * (info.position - state.q[joints])
        assert np.abs(expected).max() > 1.0, "the joints are on the gait: the gains change nothing"
        np.testing.assert_allclose(torque - before, expected, rtol=0, atol=1e-9, err_msg=f"tick {k}")


def test_a_gait_that_does_not_fit_is_refused_with_the_reason():
    gait = make_synthetic_amber_gait()
    tracker = GaitTracker.from_gait(gait)
    long = GaitTracker(**{**tracker.__dict__, "feedforward_phase": tuple(np.linspace(0, 1, 300)),
                          "feedforward_torque": np.zeros((300, 4))})
    with pytest.raises(native.NativeUnavailable, match="at most 256 feed-forward nodes"):
        NativeController(long, ControllerConfig.for_tracker(tracker))
