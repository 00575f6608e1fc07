"""driver_node: a thin ROS 2 node around AmberUdpHardware, for bring-up and monitoring.

The controller normally runs ``AmberUdpHardware`` in its own process; this node exists to move
and watch the robot without it. A loop thread (absolute 1 kHz deadlines, not an executor timer)
does read -> publish -> write each tick; ROS callbacks only leave requests for it.

Topics:
  publishes  /amber/joint_states  sensor_msgs/JointState   all 7 coordinates (x, z, pitch, joints):
                                                           position q, velocity dq, effort = commanded
                                                           joint torque (0 for the boom coordinates)
  publishes  /diagnostics          diagnostic_msgs/DiagnosticArray  transport counters, loop overruns,
                                                           state age, board status (1 Hz)
  subscribes /amber/joint_commands sensor_msgs/JointState  ``effort`` = joint torques (N m) for the
                                                           four actuated joints, by name
Service:
  ~/activate  std_srvs/SetBool    true: commands flow; false: the board gets a disabling zero command

Parameters: board_host, board_port, local_host, local_port, rate_hz (1000), publish_decimation (1),
command_timeout (0.05 s: an older command is replaced by zero torque), state_timeout (0.005 s),
activate_on_start (false).
"""

from __future__ import annotations

import array
import math
import threading
import time

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_srvs.srv import SetBool

from amber_driver.hardware import DEFAULT_BOARD_PORT, DEFAULT_STATE_TIMEOUT, AmberUdpHardware

STATE_TOPIC = "amber/joint_states"        # relative: composes with a namespace (/r1/amber/...)
COMMAND_TOPIC = "amber/joint_commands"
DIAGNOSTICS_TOPIC = "/diagnostics"


class DriverLoop:
    """The 1 kHz read -> publish -> write loop in its own thread, with absolute deadlines."""

    def __init__(self, hardware: AmberUdpHardware, *, rate_hz: float, command_timeout: float, on_state):
        self.hardware = hardware
        self.period = 1.0 / rate_hz
        self.command_timeout = command_timeout
        self.on_state = on_state
        self.ticks = 0
        self.overruns = 0
        self.stale_commands = 0
        self._command: tuple[np.ndarray, float] | None = None     # (torque, monotonic time received)
        self._activation_request: bool | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="amber_driver_loop", daemon=True)

    # requests from other threads: a single reference assignment each, read by the loop
    def set_command(self, torque: np.ndarray) -> None:
        self._command = (torque, time.monotonic())

    def request_activation(self, active: bool) -> None:
        self._activation_request = active

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=2.0)

    def _run(self) -> None:
        deadline = time.monotonic()
        while not self._stop.is_set():
            self._tick()
            deadline += self.period
            late = time.monotonic() - deadline
            if late > 0:
                self.overruns += 1
                if late > 10 * self.period:          # far behind: start afresh rather than burst
                    deadline = time.monotonic()
                continue
            self._stop.wait(-late)
        self.hardware.deactivate()

    def _tick(self) -> None:
        request, self._activation_request = self._activation_request, None
        if request is True:
            self.hardware.activate()
        elif request is False:
            self.hardware.deactivate()
        state = self.hardware.read()
        self.ticks += 1
        if state is not None:
            self.on_state(state)
        self.hardware.write(self._torque_now())

    def _torque_now(self) -> np.ndarray:
        command = self._command
        if command is None:
            return np.zeros(len(self.hardware.joint_names))
        torque, received = command
        if time.monotonic() - received > self.command_timeout:
            self.stale_commands += 1
            return np.zeros(len(self.hardware.joint_names))
        return torque


class AmberDriverNode(Node):
    def __init__(self, **node_options):
        super().__init__("amber_driver", **node_options)
        board_host = self.declare_parameter("board_host", "127.0.0.1").value
        board_port = self.declare_parameter("board_port", DEFAULT_BOARD_PORT).value
        local_host = self.declare_parameter("local_host", "127.0.0.1").value
        local_port = self.declare_parameter("local_port", DEFAULT_BOARD_PORT + 1).value
        rate_hz = self.declare_parameter("rate_hz", 1000.0).value
        self._decimation = max(1, int(self.declare_parameter("publish_decimation", 1).value))
        command_timeout = self.declare_parameter("command_timeout", 0.05).value
        state_timeout = self.declare_parameter("state_timeout", DEFAULT_STATE_TIMEOUT).value
        activate = self.declare_parameter("activate_on_start", False).value
        if not rate_hz > 0 or not command_timeout > 0:
            raise ValueError(f"rate_hz and command_timeout must be positive, got {rate_hz}, {command_timeout}")

        self.hardware = AmberUdpHardware(board_host=board_host, board_port=board_port, local_host=local_host,
                                         local_port=local_port, state_timeout=state_timeout)
        self.hardware.configure()
        self._joint_index = {name: i for i, name in enumerate(self.hardware.joint_names)}
        self.rejected_commands = 0
        self._published = 0

        self._state_publisher = self.create_publisher(JointState, STATE_TOPIC, 10)
        self._diagnostics_publisher = self.create_publisher(DiagnosticArray, DIAGNOSTICS_TOPIC, 10)
        self.create_subscription(JointState, COMMAND_TOPIC, self._on_command, 10)
        self.create_service(SetBool, "~/activate", self._on_activate)
        self.create_timer(1.0, self._publish_diagnostics)

        self.loop = DriverLoop(self.hardware, rate_hz=rate_hz, command_timeout=command_timeout,
                               on_state=self._publish_state)
        if activate:
            self.loop.request_activation(True)
        self.loop.start()
        host, port = self.hardware.local_address
        self.get_logger().info(f"driving the board at {board_host}:{board_port} from {host}:{port}")

    # ------------------------------------------------------------ loop thread
    def _publish_state(self, state) -> None:
        self._published += 1
        if self._published % self._decimation:
            return
        message = JointState()
        message.header.stamp = self.get_clock().now().to_msg()
        message.name = self.hardware.coordinate_names
        message.position = array.array("d", state.q)
        message.velocity = array.array("d", state.dq)
        effort = np.zeros(len(state.q))
        effort[3:] = self.hardware.last_command_torque
        message.effort = array.array("d", effort)
        self._state_publisher.publish(message)

    # ------------------------------------------------------------ callbacks
    def _on_command(self, message: JointState) -> None:
        problem = self._command_problem(message)
        if problem is not None:
            self.rejected_commands += 1
            self.get_logger().warning(f"joint command rejected: {problem}", throttle_duration_sec=1.0)
            return
        torque = np.zeros(len(self._joint_index))
        for name, effort in zip(message.name, message.effort, strict=True):
            torque[self._joint_index[name]] = effort
        self.loop.set_command(torque)

    def _command_problem(self, message: JointState) -> str | None:
        names = list(message.name)
        if sorted(names) != sorted(self._joint_index):
            return f"names {names} must be exactly the joints {list(self._joint_index)}"
        if len(message.effort) != len(names):
            return f"{len(message.effort)} efforts for {len(names)} names"
        if not all(math.isfinite(value) for value in message.effort):
            return "non-finite effort"
        return None

    def _on_activate(self, request: SetBool.Request, response: SetBool.Response) -> SetBool.Response:
        self.loop.request_activation(bool(request.data))
        response.success = True
        response.message = "activating" if request.data else "deactivating (zero current)"
        return response

    def _publish_diagnostics(self) -> None:
        values = self.hardware.diagnostics()
        values.update(loop_ticks=self.loop.ticks, loop_overruns=self.loop.overruns,
                      stale_commands=self.loop.stale_commands, rejected_commands=self.rejected_commands)
        status = DiagnosticStatus()
        status.name = "amber_driver: motor boards"
        board_host, board_port = self.hardware.board_address
        status.hardware_id = f"amber3m@{board_host}:{board_port}"
        age = values.get("state_age")
        if age is None:
            status.level, status.message = DiagnosticStatus.WARN, "no state from the board yet"
        elif values.get("board_status", 0) & 0xFF:
            status.level, status.message = DiagnosticStatus.ERROR, f"board fault 0x{values['board_status']:x}"
        elif age > self.hardware.state_timeout:
            status.level, status.message = DiagnosticStatus.WARN, f"state is {age * 1e3:.0f} ms old"
        else:
            status.level, status.message = DiagnosticStatus.OK, "active" if values["active"] else "inactive"
        status.values = [KeyValue(key=key, value=str(value)) for key, value in values.items()]
        message = DiagnosticArray()
        message.header.stamp = self.get_clock().now().to_msg()
        message.status = [status]
        self._diagnostics_publisher.publish(message)

    def shutdown(self) -> None:
        """Stop the loop (which sends the disabling command) and close the socket."""
        self.loop.stop()
        self.hardware.close()


def main(args=None) -> None:
    rclpy.init(args=args)
    node = None
    try:
        node = AmberDriverNode()
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.shutdown()
            node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    main()
