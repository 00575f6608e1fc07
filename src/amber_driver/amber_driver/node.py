"""amber_driver_node: the AMBER-3M motor boards as a managed ROS 2 bring-up node.

The controller normally runs ``AmberUdpHardware`` inside its own control process; this node exists to
move and watch the robot without it. Lifecycle, topics (``joint_states``, ``~/floating_base`` = boom x, z
and torso pitch then their rates, ``~/contact``, ``~/joint_commands``, ``/diagnostics``), parameters and
safety are every driver's, from ``hzd_ros.driver_node``; what is AMBER's is the hardware plugin
``amber_udp`` and its defaults: the board at 127.0.0.1:25000, a 5 ms stale-state limit.

    amber_driver_node --ros-args -p board_port:=25000 -p local_port:=25001 -p autostart:=true
"""

from __future__ import annotations

import sys

from hzd_ros.driver_node import DriverNode, run_driver

from amber_driver.hardware import DEFAULT_BOARD_PORT, DEFAULT_STATE_TIMEOUT


class AmberDriverNode(DriverNode):
    node_name = "amber_driver"
    hardware_name = "amber_udp"
    peer = "board"
    default_port = DEFAULT_BOARD_PORT
    default_state_timeout = DEFAULT_STATE_TIMEOUT


def main(args=None) -> int:
    return run_driver(AmberDriverNode, args)


if __name__ == "__main__":
    sys.exit(main())
