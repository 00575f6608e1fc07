"""The bring-up node of every robot driver: one managed node over any registered hardware.

The 1 kHz controller runs its hardware interface inside its own control process (no DDS hop per tick);
this node exists to move and watch a robot without the controller. Each driver package subclasses
:class:`DriverNode` with its defaults only (node name, hardware plugin, what its peer is called, port),
so both robots have the same lifecycle, topics, parameters, safety and diagnostics.

Lifecycle (``lifecycle_msgs`` services ``~/change_state``, ``~/get_state``)::

    configure   create the hardware by name (entry-point group ``hzd_hardware``), open its socket,
                start the loop thread: states are read (and reported), nothing is commanded
    activate    the drives may be enabled: commands flow (still never from a stale state: PacketHardware)
    deactivate  the disabling zero-current command is sent before the transition returns
    cleanup / shutdown / error   the loop stops, drives disabled, the socket is closed

Topics (relative names: they compose with a namespace, ``/r1/joint_states``)::

    joint_states          sensor_msgs/JointState     actuated joints: position, velocity, effort = the
                                                     torque last commanded (N m); at ``publish_rate``
    ~/floating_base       std_msgs/Float64MultiArray the unactuated coordinates, then their rates
                                                     (names in the layout's label)
    ~/contact             std_msgs/UInt8             bit 0 right foot, bit 1 left foot
    ~/joint_commands (sub) sensor_msgs/JointState    ``effort`` = joint torques (N m) for every actuated
                                                     joint, by name; anything else is dropped and counted;
                                                     a command older than ``command_timeout`` is replaced
                                                     by zero torque
    /diagnostics          diagnostic_msgs/DiagnosticArray  counters, loop overruns, state age, peer status

Lifecycle publishers publish only while active. The loop thread does only read -> write with absolute
deadlines (``hzd_core.timing``); publishing happens in the executor, at ``publish_rate``.
"""

from __future__ import annotations

import math
import threading
import time

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import SetParametersResult
from rclpy.lifecycle import LifecycleState, TransitionCallbackReturn
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension, MultiArrayLayout, UInt8

from hzd_core.hardware import HardwareSettings, create_hardware, hardware_names
from hzd_core.models.robot_files import load_robot_file
from hzd_core.timing import PeriodicDeadlines
from hzd_ros.managed_node import ManagedNode
from hzd_ros.parameters import ParameterSpec, check_changes, declare_parameters
from hzd_ros.startup import run_managed_node

REQUEST_TIMEOUT = 2.0       # s a lifecycle transition waits for the loop thread to apply it


def driver_parameters(*, hardware: str, peer: str, port: int, state_timeout: float) -> tuple[ParameterSpec, ...]:
    """The parameter table of a driver node; ``peer`` names the far end ("board", "bridge")."""
    return (
        ParameterSpec("hardware", hardware, "hardware interface (entry-point group hzd_hardware)",
                      choices=hardware_names()),
        ParameterSpec(f"{peer}_host", "127.0.0.1", f"address of the {peer}"),
        ParameterSpec(f"{peer}_port", port, f"UDP port of the {peer}", low=1, high=65535),
        ParameterSpec("local_host", "127.0.0.1", f"address the {peer}'s STATE packets come to"),
        ParameterSpec("local_port", port + 1, "UDP port the STATE packets come to (0: any free port)",
                      low=0, high=65535),
        ParameterSpec("rate_hz", 1000.0, "rate of the read -> write loop, Hz", low=10.0, high=2000.0),
        ParameterSpec("publish_rate", 100.0, "rate of joint_states, floating_base and contact, Hz",
                      low=1.0, high=1000.0),
        ParameterSpec("diagnostics_period", 1.0, "seconds between /diagnostics messages", low=0.05, high=60.0),
        ParameterSpec("command_timeout", 0.05, "a joint command older than this (s) is replaced by zero torque",
                      low=0.001, high=1.0),
        ParameterSpec("state_timeout", state_timeout, "a state older than this (s) disables the drives",
                      low=0.001, high=0.5),
        ParameterSpec("model_file", "", "robot model file (empty: the packaged model)"),
        ParameterSpec("robot_file", "", "robot description file (YAML over a URDF, docs/robots.md) of the robot "
                      "driven: loaded, checked against Pinocchio and registered at configure; its derived parameter "
                      "file is the model (not with model_file), and its robot must run on this node's hardware"),
        ParameterSpec("subject", "", "the wearer inside an exoskeleton, HEIGHT,MASS[,THIGH,SHANK] in m and kg "
                      "(empty: none; robots without a wearer ignore it)"),
        ParameterSpec("autostart", False, "configure and activate at start; off by default, unlike the "
                      "controller's: a bring-up node enables the drives for whatever publishes joint_commands, so "
                      "an operator turns it on"),
    )


class DriverLoop:
    """read -> write every period in a thread of its own; requests from other threads are applied by it."""

    def __init__(self, hardware, *, period: float, command_timeout: float, clock=time.monotonic):
        self.hardware = hardware
        self.command_timeout = float(command_timeout)
        self._clock = clock
        self.deadlines = PeriodicDeadlines(period, clock())          # skips late ticks, never bursts
        self.ticks = 0
        self.stale_commands = 0
        self.errors = 0
        self.last_error = ""
        self.latest_state = None
        self._zero = np.zeros(len(hardware.joint_names))
        self._command: tuple[np.ndarray, float] | None = None      # (torque, clock time received)
        self._request: tuple[bool, threading.Event] | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="hzd-driver-loop", daemon=True)

    # requests from other threads: one reference assignment each, taken by the loop
    def set_command(self, torque: np.ndarray) -> None:
        self._command = (torque, self._clock())

    def set_active(self, active: bool) -> bool:
        """Activate or deactivate the hardware from the loop thread; True once it has been applied."""
        applied = threading.Event()
        self._request = (bool(active), applied)
        return applied.wait(REQUEST_TIMEOUT)

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        """Stop after the current tick; the loop disables the drives on its way out."""
        self._stop.set()
        if self._thread.is_alive() and self._thread is not threading.current_thread():
            self._thread.join(REQUEST_TIMEOUT)

    def _run(self) -> None:
        self.deadlines.restart(self._clock())
        try:
            while not self._stop.is_set():
                self._tick()
                due = self.deadlines.tick_finished(self._clock())
                self._stop.wait(max(0.0, due - self._clock()))
        finally:
            self.hardware.deactivate()

    def _tick(self) -> None:
        request, self._request = self._request, None
        if request is not None:
            active, applied = request
            if active:
                self._command = None                                 # never a command from before activation
                self.hardware.activate()
            else:
                self.hardware.deactivate()
            applied.set()
        self.latest_state = self.hardware.read()
        self.ticks += 1
        if not self.hardware.active:
            return
        try:
            self.hardware.write(self._torque_now())
        except Exception as error:  # noqa: BLE001 -- any failure to command ends in the safe state, reported
            self.errors += 1
            self.last_error = f"{type(error).__name__}: {error}"
            self.hardware.deactivate()

    def _torque_now(self) -> np.ndarray:
        command = self._command
        if command is None:
            return self._zero
        torque, received = command
        if self._clock() - received > self.command_timeout:
            self.stale_commands += 1
            return self._zero
        return torque


class DriverNode(ManagedNode):
    """A managed bring-up node over one hardware plugin. Subclasses set the class attributes."""

    node_name = "driver"
    hardware_name = ""          # the default plugin
    peer = "peer"               # how parameters and diagnostics name the far end
    default_port = 25000
    default_state_timeout = 0.005

    def __init__(self, **node_options):
        super().__init__(self.node_name, **node_options)
        self.specs = self.parameter_table()
        self.parameters = declare_parameters(self, self.specs)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.hardware = None
        self.loop: DriverLoop | None = None
        self.rejected_commands = 0
        self.ignored_commands = 0           # well-formed, but the node was not active
        self._timers = []
        self._joint_publisher = self.create_lifecycle_publisher(JointState, "joint_states", 10)
        self._base_publisher = self.create_lifecycle_publisher(Float64MultiArray, "~/floating_base", 10)
        self._contact_publisher = self.create_lifecycle_publisher(UInt8, "~/contact", 10)
        self._diagnostics_publisher = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self.create_subscription(JointState, "~/joint_commands", self._on_command, 10)

    @classmethod
    def parameter_table(cls) -> tuple[ParameterSpec, ...]:
        return driver_parameters(hardware=cls.hardware_name, peer=cls.peer, port=cls.default_port,
                                 state_timeout=cls.default_state_timeout)

    # ------------------------------------------------------------ lifecycle
    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        p = self.parameters
        try:
            self.hardware = create_hardware(p["hardware"], HardwareSettings(
                peer_host=p[f"{self.peer}_host"], peer_port=p[f"{self.peer}_port"], local_host=p["local_host"],
                local_port=p["local_port"], state_timeout=p["state_timeout"], model_file=self._model_file(),
                subject=p["subject"]))
            self.hardware.configure()
        except (ValueError, OSError) as error:       # a bad model or wearer, a port in use: say so, stay unconfigured
            self.last_transition_error = f"{type(error).__name__}: {error}"
            self.get_logger().error(f"configure failed: {self.last_transition_error}")
            self.release()
            return TransitionCallbackReturn.FAILURE
        coordinates = list(self.hardware.coordinate_names)
        self._joint_index = {name: i for i, name in enumerate(self.hardware.joint_names)}
        self._base_names = [name for name in coordinates if name not in self._joint_index]
        # where the published values sit in q / dq, found once
        self._joint_columns = [coordinates.index(name) for name in self.hardware.joint_names]
        self._base_columns = [coordinates.index(name) for name in self._base_names]
        self._base_label = " ".join(self._base_names + [f"d{name}" for name in self._base_names])
        self.loop = DriverLoop(self.hardware, period=1.0 / p["rate_hz"], command_timeout=p["command_timeout"])
        self.loop.start()
        self._timers = [self.create_timer(1.0 / p["publish_rate"], self._publish_state),
                        self.create_timer(p["diagnostics_period"], self._publish_diagnostics)]
        host, port = self.hardware.local_address
        self.get_logger().info(f"{p['hardware']}: listening on {host}:{port} for the {self.peer} at "
                               f"{p[f'{self.peer}_host']}:{p[f'{self.peer}_port']}")
        return TransitionCallbackReturn.SUCCESS

    def _model_file(self) -> str | None:
        """The model the hardware converts with: ``robot_file``'s derived parameter file, ``model_file``, or None
        (the packaged one). ValueError for both given, a bad robot file, or a robot of other hardware."""
        p = self.parameters
        if not p["robot_file"]:
            return p["model_file"] or None
        if p["subject"]:
            raise ValueError(f"robot_file {p['robot_file']} and subject {p['subject']}: a robot file's robot carries "
                             "no wearer")
        if p["model_file"]:
            raise ValueError(f"robot_file {p['robot_file']} and model_file {p['model_file']}: give one (a robot "
                             "file's model is the parameter file derived from it)")
        robot = load_robot_file(p["robot_file"]).robot
        if robot.hardware != p["hardware"]:
            runs_on = f"runs on {robot.hardware} hardware" if robot.hardware else "has no hardware (simulation only)"
            raise ValueError(f"{p['robot_file']}: robot {robot.name!r} {runs_on}, this node drives {p['hardware']}")
        return str(robot.model_file)

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        if not self.loop.set_active(True):
            self.get_logger().error("activate: the driver loop did not respond")
            return TransitionCallbackReturn.FAILURE
        return super().on_activate(state)

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        if not self.loop.set_active(False):          # the loop is gone: disable from here
            self.hardware.deactivate()
        return super().on_deactivate(state)

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.release()
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.release()
        return TransitionCallbackReturn.SUCCESS

    def release(self) -> None:
        """Stop the loop (drives disabled on its way out), then close the socket; safe to call twice."""
        for timer in self._timers:
            self.destroy_timer(timer)
        self._timers = []
        loop, self.loop = self.loop, None
        if loop is not None:
            loop.stop()
        hardware, self.hardware = self.hardware, None
        if hardware is not None:
            hardware.close()

    def _on_set_parameters(self, parameters) -> SetParametersResult:
        _, refused = check_changes(parameters, {spec.name: spec for spec in self.specs})
        return SetParametersResult(successful=not refused, reason=refused)

    # ------------------------------------------------------------ commands
    def _on_command(self, message: JointState) -> None:
        loop = self.loop
        if loop is None or not self.hardware.active:
            self.ignored_commands += 1
            return
        problem = self._command_problem(message)
        if problem is not None:
            self.rejected_commands += 1
            self.get_logger().warning(f"joint command dropped: {problem}; {self.rejected_commands} dropped so far",
                                      throttle_duration_sec=1.0)
            return
        torque = np.zeros(len(self._joint_index))
        for name, effort in zip(message.name, message.effort, strict=True):
            torque[self._joint_index[name]] = effort
        loop.set_command(torque)

    def _command_problem(self, message: JointState) -> str | None:
        names = list(message.name)
        if sorted(names) != sorted(self._joint_index) or len(set(names)) != len(names):
            return f"names {names} must be exactly the joints {list(self._joint_index)}"
        if len(message.effort) != len(names):
            return f"{len(message.effort)} efforts for {len(names)} names"
        if not all(math.isfinite(value) for value in message.effort):
            return "non-finite effort"
        return None

    # ------------------------------------------------------------ publishing (executor thread)
    def _publish_state(self) -> None:
        loop, hardware = self.loop, self.hardware
        state = loop.latest_state if loop is not None else None
        if state is None:
            return
        stamp = self.get_clock().now().to_msg()
        joints, base = self._joint_columns, self._base_columns
        message = JointState(name=list(hardware.joint_names), position=[float(state.q[i]) for i in joints],
                             velocity=[float(state.dq[i]) for i in joints],
                             effort=[float(v) for v in getattr(hardware, "last_command_torque", np.zeros(len(joints)))])
        message.header.stamp = stamp
        self._joint_publisher.publish(message)
        size = 2 * len(base)
        layout = MultiArrayLayout(dim=[MultiArrayDimension(label=self._base_label, size=size, stride=size)])
        self._base_publisher.publish(Float64MultiArray(
            layout=layout, data=[float(state.q[i]) for i in base] + [float(state.dq[i]) for i in base]))
        self._contact_publisher.publish(UInt8(data=int(bool(state.contact[0])) | (int(bool(state.contact[1])) << 1)))

    def _publish_diagnostics(self) -> None:
        loop, hardware = self.loop, self.hardware
        if loop is None or hardware is None:
            return
        values = hardware.diagnostics()
        values.update(loop_ticks=loop.ticks, loop_overruns=loop.deadlines.overruns,
                      loop_skipped=loop.deadlines.skipped, loop_errors=loop.errors, last_loop_error=loop.last_error,
                      stale_commands=loop.stale_commands, rejected_commands=self.rejected_commands,
                      ignored_commands=self.ignored_commands)
        peer_status = values.get(f"{self.peer}_status", 0)
        age = values.get("state_age")
        if loop.errors:
            level, text = DiagnosticStatus.ERROR, f"commanding failed, drives disabled: {loop.last_error}"
        elif age is None:
            level, text = DiagnosticStatus.WARN, f"no state from the {self.peer} yet"
        elif peer_status & 0xFF:
            level, text = DiagnosticStatus.ERROR, f"{self.peer} fault 0x{peer_status:x}"
        elif age > hardware.state_timeout:
            level, text = DiagnosticStatus.WARN, f"state is {age * 1e3:.0f} ms old: drives disabled"
        else:
            level, text = DiagnosticStatus.OK, "active" if hardware.active else "inactive"
        p = self.parameters
        status = DiagnosticStatus(
            level=level, message=text, name=f"{self.get_fully_qualified_name()}: {self.peer}",
            hardware_id=f"{p['hardware']}@{p[f'{self.peer}_host']}:{p[f'{self.peer}_port']}",
            values=[KeyValue(key=key, value=str(value)) for key, value in values.items()])
        message = DiagnosticArray(status=[status])
        message.header.stamp = self.get_clock().now().to_msg()
        self._diagnostics_publisher.publish(message)


def run_driver(node_class, args=None) -> int:
    """A driver node's ``main``: spin until SIGINT / shutdown, then disable the drives and close.
    Exit status 2 when a parameter is refused or autostart fails (the message says which and why)."""
    return run_managed_node(f"{node_class.node_name}_node", node_class, args=args, specs=node_class.parameter_table(),
                            summary=f"{node_class.node_name}: the {node_class.hardware_name} hardware as a "
                                    "managed bring-up node")
