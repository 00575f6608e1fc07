"""Bring-up node for the Atalante motor-driver bridge: a thin ROS 2 lifecycle node over AtalanteHardware.

The 1 kHz controller runs ``AtalanteHardware`` inside its own process (no DDS hop per tick);
this node is for bring-up and monitoring: it walks the hardware through its lifecycle,
publishes what the bridge reports and forwards torque commands.

Lifecycle (``lifecycle_msgs`` services ``~/change_state``, ``~/get_state``):
  configure  -> build the model (``subject`` parameter), open the UDP socket
  activate   -> commands flow; publishers publish
  deactivate -> a disabling zero-current command is sent at once; commands are ignored
  cleanup / shutdown -> the socket is closed

Topics (node namespace ``~`` = ``/atalante_driver``):
  /joint_states            sensor_msgs/JointState: 12 joints, position, velocity, effort = torque from
                           the measured current (published at ``publish_rate`` while active)
  ~/floating_base          std_msgs/Float64MultiArray: x, y, z, roll, pitch, yaw, then their rates
  ~/contact                std_msgs/UInt8: bit 0 right sole, bit 1 left sole
  ~/torque_command (sub)   std_msgs/Float64MultiArray: 12 joint torques (N m), the model's actuated order;
                           a message of another length or with non-finite values is dropped, counted, and
                           logged (throttled)
  /diagnostics             diagnostic_msgs/DiagnosticArray: every transport counter, once per
                           ``diagnostics_period`` (also while inactive)

Parameters: bridge_host, bridge_port, local_port, publish_rate (Hz), diagnostics_period (s),
subject ("" = empty exoskeleton, or "HEIGHT,MASS[,THIGH,SHANK]"), autostart (configure + activate).
"""

from __future__ import annotations

import math
import sys

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.executors import ExternalShutdownException
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, UInt8

from atalante_driver.hardware import DEFAULT_BRIDGE_PORT, AtalanteHardware
from atalante_driver.sim_exo import parse_subject
from hzd_core.models.atalante import build_model


class AtalanteDriverNode(LifecycleNode):
    def __init__(self, **kwargs):
        super().__init__("atalante_driver", **kwargs)
        self.declare_parameter("bridge_host", "127.0.0.1")
        self.declare_parameter("bridge_port", DEFAULT_BRIDGE_PORT)
        self.declare_parameter("local_port", DEFAULT_BRIDGE_PORT + 1)
        self.declare_parameter("publish_rate", 100.0)
        self.declare_parameter("diagnostics_period", 1.0)
        self.declare_parameter("subject", "")
        self.declare_parameter("autostart", False)
        self.hardware: AtalanteHardware | None = None
        self.rejected_commands = 0
        self._timers = []
        # relative names: namespaces compose (/r1/joint_states)
        self._joint_publisher = self.create_lifecycle_publisher(JointState, "joint_states", 10)
        self._base_publisher = self.create_lifecycle_publisher(Float64MultiArray, "~/floating_base", 10)
        self._contact_publisher = self.create_lifecycle_publisher(UInt8, "~/contact", 10)
        self._diagnostics_publisher = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self.create_subscription(Float64MultiArray, "~/torque_command", self._on_torque_command, 10)

    # ------------------------------------------------------------ lifecycle
    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        try:
            model = build_model(parse_subject(self._parameter("subject") or None, None))
            self.hardware = AtalanteHardware(
                bridge_host=self._parameter("bridge_host"), bridge_port=self._parameter("bridge_port"),
                local_port=self._parameter("local_port"), model=model)
            self.hardware.configure()
        except (ValueError, OSError) as error:
            self.get_logger().error(f"configure failed: {error}")
            self.hardware = None
            return TransitionCallbackReturn.FAILURE
        rate = float(self._parameter("publish_rate"))
        self._timers = [self.create_timer(1.0 / max(rate, 1.0), self._publish_state),
                        self.create_timer(float(self._parameter("diagnostics_period")), self._publish_diagnostics)]
        host, port = self.hardware.local_address
        self.get_logger().info(f"listening on {host}:{port} for the bridge at "
                               f"{self._parameter('bridge_host')}:{self._parameter('bridge_port')}")
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.hardware.activate()
        return super().on_activate(state)

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.hardware.deactivate()
        return super().on_deactivate(state)

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._release()
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._release()
        return TransitionCallbackReturn.SUCCESS

    def _release(self) -> None:
        for timer in self._timers:
            self.destroy_timer(timer)
        self._timers = []
        if self.hardware is not None:
            self.hardware.close()
            self.hardware = None

    def _parameter(self, name: str):
        return self.get_parameter(name).value

    # ------------------------------------------------------------ traffic
    def _on_torque_command(self, message: Float64MultiArray) -> None:
        values = list(message.data)
        if self.hardware is None:
            return
        if len(values) != len(self.hardware.joint_names) or not all(math.isfinite(v) for v in values):
            self.rejected_commands += 1
            self.get_logger().warning(
                f"dropped a torque command with {len(values)} values (need {len(self.hardware.joint_names)} "
                f"finite ones); {self.rejected_commands} dropped so far", throttle_duration_sec=1.0)
            return
        self.hardware.read()          # take the newest state first: the write's watchdog judges its age
        self.hardware.write(values)

    def _publish_state(self) -> None:
        state = self.hardware.read() if self.hardware is not None else None
        if state is None:
            return
        joints = JointState()
        joints.header.stamp = self.get_clock().now().to_msg()
        joints.name = list(self.hardware.joint_names)
        joints.position = [float(v) for v in state.q[6:]]
        joints.velocity = [float(v) for v in state.dq[6:]]
        measured = state.extra["measured_current"]
        joints.effort = [float(v) for v in self.hardware.transmission.current_to_torque(measured)]
        self._joint_publisher.publish(joints)
        self._base_publisher.publish(Float64MultiArray(data=[float(v) for v in list(state.q[:6]) + list(state.dq[:6])]))
        self._contact_publisher.publish(UInt8(data=int(state.contact[0]) | (int(state.contact[1]) << 1)))

    def _publish_diagnostics(self) -> None:
        if self.hardware is None:
            return
        values = self.hardware.diagnostics()
        values["rejected_commands"] = self.rejected_commands
        status = DiagnosticStatus(name="atalante_driver: bridge", hardware_id="atalante")
        stale = values.get("state_age", math.inf) > self.hardware.state_timeout
        status.level = DiagnosticStatus.WARN if stale else DiagnosticStatus.OK
        status.message = "no fresh state from the bridge" if stale else "ok"
        status.values = [KeyValue(key=key, value=str(value)) for key, value in values.items()]
        message = DiagnosticArray(status=[status])
        message.header.stamp = self.get_clock().now().to_msg()
        self._diagnostics_publisher.publish(message)


def main(argv=None) -> int:
    rclpy.init(args=argv)
    node = AtalanteDriverNode()
    try:
        if node.get_parameter("autostart").value:
            node.trigger_configure()
            node.trigger_activate()
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node._release()
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
