"""atalante_driver_node: the exoskeleton's motor-driver bridge as a managed ROS 2 bring-up node.

The controller normally runs ``AtalanteHardware`` inside its own control process; this node exists to
move and watch the exoskeleton without it. Lifecycle, topics (``joint_states``: 12 joints,
``~/floating_base`` = x, y, z, roll, pitch, yaw then their rates, ``~/contact``, ``~/joint_commands``,
``/diagnostics``), parameters and safety are every driver's, from ``hzd_ros.driver_node``; what is
Atalante's is the hardware plugin ``atalante_udp`` and its defaults: the bridge at 127.0.0.1:26000, the
bridge's 50 ms state watchdog, and the ``subject`` parameter (the wearer, "HEIGHT,MASS[,THIGH,SHANK]").

    atalante_driver_node --ros-args -p bridge_port:=26000 -p local_port:=26001 -p autostart:=true
"""

from __future__ import annotations

import sys

import yaml
from hzd_ros.driver_node import DriverNode, run_driver

from atalante_driver.hardware import DEFAULT_BRIDGE_PORT
from hzd_core.models import model_file_for


def bridge_state_watchdog() -> float:
    """The bridge's own stale-state limit (s), from the packaged model file."""
    with open(model_file_for("atalante")) as handle:
        return float(yaml.safe_load(handle)["drivers"]["state_watchdog"])


class AtalanteDriverNode(DriverNode):
    node_name = "atalante_driver"
    hardware_name = "atalante_udp"
    peer = "bridge"
    default_port = DEFAULT_BRIDGE_PORT
    default_state_timeout = bridge_state_watchdog()


def main(args=None) -> int:
    return run_driver(AtalanteDriverNode, args)


if __name__ == "__main__":
    sys.exit(main())
