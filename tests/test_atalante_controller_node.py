"""controller_node drives the simulated exoskeleton through the Atalante driver, as separate processes.

The standing placeholder gait (time phase, degree 7, a leg relabelling every 0.6 s) exercises the
node's atalante_udp hardware: per-joint torque limits, sole contacts, current commands over UDP.
"""

from __future__ import annotations

import json

import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import UInt32
from support import python_module, wait_for

from hzd_core.atalante.gaits import standing_gait
from hzd_core.flat_foot.mujoco import FALL_COM_HEIGHT
from hzd_core.udp import free_udp_port

LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)


def test_controller_node_drives_the_exoskeleton_through_the_driver(processes, tmp_path):
    gait_file = standing_gait().save(tmp_path / "standing.yaml")
    bridge_port, driver_port = free_udp_port(), free_udp_port()
    controller = processes.start("controller", python_module(
        "hzd_controller.node", "--ros-args", "-p", f"gait_file:={gait_file}", "-p", "hardware:=atalante_udp",
        "-p", f"board_port:={bridge_port}", "-p", f"local_port:={driver_port}", "-p", "kp:=3000.0",
        "-p", "kd:=60.0", "-p", "stale_timeout:=0.02"))
    summary_file = tmp_path / "sim_exo.json"
    exo = processes.start("sim_exo", python_module(
        "atalante_driver.sim_exo", "--bridge-port", bridge_port, "--driver-port", driver_port,
        "--initial-gait", gait_file, "--hold-until-command", "--summary", summary_file))

    rclpy.init()
    node = Node("atalante_node_probe")
    steps, modes = [0], set()
    node.create_subscription(UInt32, "/controller/step_count", lambda m: steps.__setitem__(0, m.data), LATCHED)

    def on_diagnostics(message):
        for status in message.status:
            modes.update(item.value for item in status.values if item.key == "mode")

    node.create_subscription(DiagnosticArray, "/diagnostics", on_diagnostics, 10)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    try:
        def three_steps():
            executor.spin_once(timeout_sec=0.05)
            # and at least one diagnostics message: three steps can take less than DDS discovery does
            return (steps[0] >= 3 and "walking" in modes) or not controller.running or not exo.running

        wait_for(three_steps, timeout=60)
    finally:
        executor.remove_node(node)
        node.destroy_node()
        rclpy.try_shutdown()
    assert exo.stop() == 0 and controller.stop() == 0, controller.log() + exo.log()
    summary = json.loads(summary_file.read_text())
    assert steps[0] >= 3, f"{steps[0]} leg switches; modes {modes}\n{controller.log()[-2000:]}"
    assert "walking" in modes and "damping" not in modes, modes
    assert summary["commands_applied"] > 1000 and summary["watchdog_trips"] == 0, summary
    assert summary["com_height"] > FALL_COM_HEIGHT, summary
    assert sum(value for key, value in summary["counters"].items() if key.startswith("dropped")) == 0
