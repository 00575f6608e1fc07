"""The HZD controller drives the simulated exoskeleton through the driver, in closed loop over loopback.

No optimised 3D gait exists yet, so the gait is the standing placeholder (time phase, degree 7,
12 joints): every 0.6 s the controller relabels the legs as at a footstrike and blends the desired
outputs. The posture is invariant under the relabelling R, so it must hold through every switch;
a wrong R (or a sign error in the driver's torque -> current -> torque chain) shows as a jump or a fall.
"""


import numpy as np
import pytest

from atalante_driver.lockstep import lockstep_exoskeleton, run_lockstep
from hzd_core.atalante.gaits import standing_gait
from hzd_core.atalante.model import build_model
from hzd_core.control.config import ControllerConfig
from hzd_core.control.controller import HzdController, Mode
from hzd_core.control.tracker import GaitTracker
from hzd_core.human import random_subjects

KP, KD = 3000.0, 60.0          # joint PD for a 75-150 kg exoskeleton (armature 0.3-0.6 kg m^2)


def make_controller(model, gait) -> HzdController:
    tracker = GaitTracker.from_gait(gait)
    config = ControllerConfig.for_tracker(
        tracker, kp=KP, kd=KD, kd_damping=20.0, torque_limit=model.actuator_array("torque"),
        foot_order=("right_sole", "left_sole"), stale_timeout=0.01, filter_reference="command")
    return HzdController(tracker, config)


def run_closed_loop(model, gait, *, duration: float):
    """Lockstep: the controller answers every state; its clock is the bridge's (simulated) time."""
    controller = make_controller(model, gait)
    infos = []
    with lockstep_exoskeleton(model, gait.post_impact_q) as (_, exo, hardware):
        run_lockstep(controller, exo, hardware, duration=duration, on_tick=lambda _, info: infos.append(info))
    return controller, exo, hardware, infos


@pytest.mark.parametrize("subject", [None, random_subjects(1, seed=55)[0]], ids=["empty", "subject"])
def test_controller_holds_the_posture_through_stance_switches(subject):
    model = build_model(subject)
    gait = standing_gait(model, step_duration=0.6)
    controller, exo, hardware, infos = run_closed_loop(model, gait, duration=2.0)
    assert {info.mode for info in infos} == {Mode.WALKING}
    assert controller.data.steps == 3                       # 2.0 s / 0.6 s per "step"
    assert sum(info.impact for info in infos) == 3
    assert {info.stance_foot for info in infos} == {"right_sole", "left_sole"}
    assert exo.watchdog_trips == 0 and hardware.watchdog_commands <= 1
    # the posture held: every joint near its target, feet flat on the ground, pelvis at height
    np.testing.assert_allclose(exo.sim.q[6:], gait.post_impact_q[6:], atol=0.03)
    assert abs(exo.sim.q[2] - gait.post_impact_q[2]) < 0.01
    assert np.all(exo.sim.foot_contacts())
    # the commanded positions stayed continuous through the relabelling (no jump at the switches)
    positions = np.array([info.position for info in infos])
    assert np.max(np.abs(np.diff(positions, axis=0))) < 0.002
