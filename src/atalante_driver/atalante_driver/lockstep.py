"""The controller walking the simulated exoskeleton through the real driver and protocol, in lockstep.

The bridge (``SimExo``) sends a STATE, waits for the COMMAND that answers it, then steps its physics;
the controller answers each new state as it comes, on the bridge's simulated clock. Faster than real
time and free of timing effects: what tests and benchmarks of the closed loop use. ``protocol_pair`` is
the driver and bridge for the lockstep network channel of ``hzd_core.evaluation.network``
(registered in the ``hzd_protocol_pairs`` entry-point group).

    with lockstep_exoskeleton(model, gait.post_impact_q) as (sim, exo, hardware):
        run_lockstep(controller, exo, hardware, duration=2.0, on_tick=lambda state, info: ...)
"""

from __future__ import annotations

import dataclasses
import select
import threading
from contextlib import contextmanager

from atalante_driver.hardware import DEFAULT_BRIDGE_PORT, AtalanteHardware
from atalante_driver.sim_exo import SimExo
from hzd_core.flat_foot.mujoco import FlatFootMujocoSim
from hzd_core.udp import free_udp_port


@contextmanager
def lockstep_exoskeleton(model, q, dq=None):
    """(sim, bridge, active hardware) on 127.0.0.1, the robot at ``q``, ``dq``; everything closed after."""
    sim = FlatFootMujocoSim(model)
    sim.reset(q, dq)
    driver_port = free_udp_port()
    exo = SimExo(sim, driver_port=driver_port).open()
    hardware = AtalanteHardware(bridge_port=exo.endpoint.local_address[1], local_port=driver_port, model=model)
    try:
        hardware.configure()
        hardware.activate()
        yield sim, exo, hardware
    finally:
        hardware.close()
        exo.close()


def run_lockstep(controller, exo: SimExo, hardware, *, duration: float, lockstep_timeout: float = 0.2,
                 on_tick=None, should_stop=lambda: False) -> None:
    """Run the bridge for ``duration`` simulated seconds in a thread; answer every new state with
    ``controller.update`` (its clock: the bridge's time) and call ``on_tick(state, info)`` after each."""
    bridge = threading.Thread(target=exo.run, kwargs={"duration": duration, "realtime": False,
                                                      "lockstep_timeout": lockstep_timeout,
                                                      "should_stop": should_stop})
    bridge.start()
    last_sequence = None
    try:
        while bridge.is_alive():
            readable, _, _ = select.select([hardware.fileno()], [], [], 0.05)
            state = hardware.read() if readable else None
            if state is None or state.sequence == last_sequence:
                continue
            last_sequence = state.sequence
            now = state.extra["bridge_time"]
            # the controller's clock is the simulated one; the hardware keeps its own (wall-clock) stamp
            torque, info = controller.update(dataclasses.replace(state, stamp=now), now)
            hardware.write(torque)
            if on_tick is not None:
                on_tick(state, info)
    finally:
        bridge.join()


def protocol_pair(board_sim, *, engine, clock, state_timeout, driver_address):
    """(driver hardware, simulated bridge, the bridge's address) around ``board_sim``."""
    bridge_address = ("127.0.0.1", DEFAULT_BRIDGE_PORT)
    hardware = AtalanteHardware(bridge_host=bridge_address[0], bridge_port=bridge_address[1],
                                local_host=driver_address[0], local_port=driver_address[1],
                                model=engine.sim.model, clock=clock, state_timeout=state_timeout)
    bridge = SimExo(board_sim, bridge_host=bridge_address[0], bridge_port=bridge_address[1],
                    driver_host=driver_address[0], driver_port=driver_address[1])
    return hardware, bridge, bridge_address
