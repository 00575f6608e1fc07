"""The controller through the real AMBER protocol against the simulated board (MuJoCo), in lockstep.

Real UDP sockets on 127.0.0.1, real MuJoCo; one board tick (state out, newest command applied,
1 ms of physics) then one controller tick (read, update, write). This checks the conventions end
to end: coordinate and contact order, torque sign (a wrong sign makes the PD diverge within
~0.1 s), and that the torque the board applies is the one the controller computed.
"""

import select

import numpy as np
import pytest

pytest.importorskip("mujoco")

from amber_driver.sim_board import SimBoard  # noqa: E402
from hzd_controller.hardware_factory import make_hardware  # noqa: E402
from hzd_core.amber3m.synthetic import make_synthetic_amber_gait, synthetic_state  # noqa: E402
from hzd_core.control import ControllerConfig, GaitTracker, HzdController, Mode  # noqa: E402
from hzd_core.planar.mujoco import PlanarMujocoSim  # noqa: E402
from hzd_core.udp import free_udp_port


def test_controller_drives_the_simulated_board_through_the_protocol():
    gait = make_synthetic_amber_gait()
    sim = PlanarMujocoSim()
    q, _ = synthetic_state(gait, 0.3)
    sim.reset(sim.place_on_ground(q))

    driver_port = free_udp_port()
    board = SimBoard(sim, board_port=0, driver_port=driver_port).open()
    hardware = make_hardware("amber_udp", gait, board_host="127.0.0.1", board_port=board.endpoint.local_address[1],
                             local_port=driver_port)
    tracker = GaitTracker.from_gait(gait)
    controller = HzdController(tracker, ControllerConfig.for_tracker(tracker, stale_timeout=0.05))
    infos = []
    try:
        hardware.configure()
        hardware.activate()
        for _ in range(200):
            board.tick()
            select.select([hardware.fileno()], [], [], 0.2)
            state = hardware.read()
            torque, info = controller.update(state, state.stamp if state is not None else 0.0)
            hardware.write(torque)
            infos.append(info)
    finally:
        hardware.close()
        board.close()

    assert all(info.mode is Mode.WALKING for info in infos[:150]), {info.reason for info in infos}
    assert board.commands_applied >= 190
    # the board applies (through current commands) the torque the controller computed one tick before
    np.testing.assert_allclose(board.applied_torque, np.clip(infos[-2].torque, -60, 60), atol=0.01)
    # the swing leg (no load) tracks its commanded position: the torque sign convention holds
    swing_error = [np.abs(info.state.q[5:7] - info.position[2:4]).max() for info in infos[100:150]]
    assert max(swing_error) < 0.05, max(swing_error)
    first = infos[0]
    assert first.state.contact.tolist() == [True, False] and first.stance_foot == "right_foot"
