"""Lifecycle abuse on every lifecycle node of the stack, as separate processes, walking included.

controller_node, amber_driver_node and atalante_driver_node each get every transition id (0-255) and
label that their current state does not offer, twice, in unconfigured, inactive, active and finalized:
each is answered as failed, the state stays, the process lives. A controller walking the MuJoCo AMBER
(simulated board over UDP) gets the same while it walks, and keeps walking: its step count goes on and
its loop never leaves ``walking``.
"""

from __future__ import annotations

import pytest
from diagnostic_msgs.msg import DiagnosticArray
from lifecycle_clients import LifecycleClient
from lifecycle_msgs.msg import State, Transition
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import UInt32
from support import REPO, python_module, start_walking_amber

from hzd_core.udp import free_udp_port

GAIT = REPO / "docs" / "results" / "gaits" / "amber3m_w1_1_w2_1.yaml"
LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)



NODES = {
    "/controller": lambda: python_module("hzd_controller.node", "--ros-args", "-p", f"gait_file:={GAIT}",
                                         "-p", "hardware:=steady", "-p", "autostart:=false", "-p", "kp:=1000"),
    "/amber_driver": lambda: python_module("amber_driver.node", "--ros-args", "-p", f"local_port:={free_udp_port()}"),
    "/atalante_driver": lambda: python_module("atalante_driver.node", "--ros-args",
                                              "-p", f"local_port:={free_udp_port()}"),
}


@pytest.mark.parametrize("name", sorted(NODES))
def test_every_unavailable_transition_is_refused_in_every_state(processes, graph, name):
    process = processes.start(name.strip("/"), NODES[name]())
    node, executor = graph
    lifecycle = LifecycleClient(node, executor, name)
    path = ((Transition.TRANSITION_CONFIGURE, State.PRIMARY_STATE_INACTIVE),
            (Transition.TRANSITION_ACTIVATE, State.PRIMARY_STATE_ACTIVE),
            (Transition.TRANSITION_DEACTIVATE, State.PRIMARY_STATE_INACTIVE),
            (Transition.TRANSITION_CLEANUP, State.PRIMARY_STATE_UNCONFIGURED),
            (Transition.TRANSITION_CONFIGURE, State.PRIMARY_STATE_INACTIVE),
            (Transition.TRANSITION_ACTIVATE, State.PRIMARY_STATE_ACTIVE),
            (Transition.TRANSITION_ACTIVE_SHUTDOWN, State.PRIMARY_STATE_FINALIZED))
    assert lifecycle.state() == State.PRIMARY_STATE_UNCONFIGURED
    refused = lifecycle.abuse()
    for transition, expected in path:
        assert lifecycle.send(transition), (name, transition, process.log()[-2000:])
        assert lifecycle.state() == expected
        refused += lifecycle.abuse()
        assert process.running, process.log()[-3000:]
    assert refused > 7 * 2 * 250
    assert "Traceback" not in process.log(), process.log()[-3000:]


def test_a_walking_controller_refuses_every_unavailable_transition_and_keeps_walking(processes, graph, tmp_path):
    controller, board = start_walking_amber(processes, tmp_path)
    node, executor = graph
    steps, modes, reasons = [0], set(), set()
    node.create_subscription(UInt32, "/controller/step_count", lambda m: steps.__setitem__(0, m.data), LATCHED)

    def on_diagnostics(message):
        for status in message.status:
            if status.name == "/controller: control loop":
                values = {item.key: item.value for item in status.values}
                modes.add(values.get("mode", ""))
                reasons.add(values.get("reason", ""))

    node.create_subscription(DiagnosticArray, "/diagnostics", on_diagnostics, 10)

    def walk_until(count: int, timeout: float = 90.0) -> None:
        for _ in range(int(timeout / 0.05)):
            executor.spin_once(timeout_sec=0.05)
            if steps[0] >= count or not controller.running or "damping" in modes:
                break
        assert controller.running and board.running, controller.log()[-3000:] + board.log()[-2000:]
        assert steps[0] >= count and "damping" not in modes, (steps[0], modes, reasons, controller.log()[-3000:])

    lifecycle = LifecycleClient(node, executor, "/controller")
    walk_until(2)
    assert lifecycle.state() == State.PRIMARY_STATE_ACTIVE
    before = steps[0]
    refused = lifecycle.abuse() + lifecycle.abuse()
    walk_until(steps[0] + 4)
    assert refused >= 4 * 250 and steps[0] >= before + 4
    assert modes <= {"walking", "waiting"}, modes
    assert lifecycle.state() == State.PRIMARY_STATE_ACTIVE
    assert "Traceback" not in controller.log(), controller.log()[-3000:]
