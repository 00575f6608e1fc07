"""controller_node: the 1 kHz HZD controller as a ROS 2 node.

The hardware interface, the controller and the :class:`ControlLoop` (read -> update -> write every
``period``) run in a *control process* of their own that never imports rclpy
(``hzd_controller.loop_process``: no DDS hop per tick, as in ros2_control, and no GIL shared with
rclpy, whose publish calls were measured to hold it for 300 ms); this node only watches and steers:

Publications
  ``controller/state``    sensor_msgs/JointState, every tick: measured q, dq (all coordinates)
  ``controller/command``  sensor_msgs/JointState, every tick: commanded joint position, velocity,
                          and effort = the torque written (N m); position NaN where nothing is
                          commanded (waiting, damping)
      QoS of both: best effort, keep last 100 (a logger must subscribe best effort; a slow
      subscriber loses samples instead of slowing anyone down). A publisher thread drains the
      control process's shared-memory sample ring every 2 ms.
  ``controller/step_count`` std_msgs/UInt32 at every footstrike; reliable, transient local, depth 1
  ``robot_description``   std_msgs/String: the robot's URDF with visual geometry (transient local)
  ``joint_states``        sensor_msgs/JointState of the actuated joints at the tf rate: measured position,
                          velocity, effort = the torque written
  ``/tf``, ``/tf_static``  tf2_msgs/TFMessage: ``odom`` -> ``base_link`` and every link below it by
                          forward kinematics of the measured state, at 100 Hz, each frame named with
                          ``frame_prefix`` (``hzd_ros.robot_view``); ``odom`` nav_msgs/Odometry of the base
  ``/diagnostics``        diagnostic_msgs/DiagnosticArray at ``diagnostics_rate`` (5 Hz): mode,
                          reason, steps, phase, overruns, period and compute statistics, the
                          driver's counters; level OK walking, WARN waiting, ERROR damping
Subscriptions
  ``controller/gait_file`` std_msgs/String: path of a gait file to switch to at the next footstrike
  ``controller/gait``     hzd_interfaces/Gait (the planner's message), likewise
  ``cmd_vel``             geometry_msgs/Twist: linear.x, the forward speed (m/s) to walk. At each
                          footstrike the next step takes the gait of the speed library
                          (``speed_library``) for the commanded speed, interpolated between its two
                          entries around it, at most ``max_speed_change_per_step`` from the speed of
                          the step before, corrected step to step from the measured speed
                          (``speed_step_carry``, ``max_speed_correction``: gait_blend.SpeedRegulator)
                          so that the next step walks the command; the speed is clamped to the
                          library's range (zero: the slowest gait; standing still is not a gait).
                          Other nonzero components are ignored, a non-finite command refused, both
                          counted; the latest valid command wins. Reported on /diagnostics (``speed_*``, ``cmd_vel_*``)
  ``cmd_step_length``     std_msgs/Float64: a step length (m) to walk, the speed of the library's gait
                          with that step (the slowest, where two speeds share it), then as cmd_vel;
                          the exoskeleton's wearer picks a step length rather than a speed
Services
  ``controller/reset``    std_srvs/Trigger: leave the damping mode, restart from the measured pose

Parameters: gait_file (required), robot_file (a robot description file over a URDF, docs/robots.md;
empty: a packaged robot), hardware ("amber_udp" | "atalante_udp" | "steady"; empty: the gait's robot's own; for the
exoskeleton, board_host/board_port name the motor-driver bridge, and its gaits want stiffer gains,
e.g. kp 1000, kd 30), board_host, board_port,
local_port, period, busy_wait (s spun before each deadline), state_wait (s a tick waits for a late
state), phase_lead (s from a packet's arrival to its tick), kp, kd, kd_damping, feedforward,
stale_timeout, blend_fraction,
filter_reference, initial_stance, contact_min_phase, phase_overshoot, diagnostics_rate,
gil_switch_interval (s, Python's thread switch interval while running: how long the loop thread
can wait for the GIL), realtime_priority (0: normal scheduling; 1-99: SCHED_FIFO for the loop
thread, needs CAP_SYS_NICE), control_cpu (-1: not pinned; else the CPU the control process is
pinned to), speed_library (the gait library over speed that cmd_vel walks; empty: the packaged one of
the gait's robot), max_speed_change_per_step (m/s), speed_step_carry (the step-to-step speed model's
carry-over; negative: the robot's, 0: no regulation), max_speed_correction (m/s).
"""

from __future__ import annotations

import json
import math
import os
import sys
import threading
import time
from array import array
from collections import deque

import numpy as np
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Twist
from hzd_ros.managed_node import ManagedNode
from hzd_ros.parameters import check_changes, declare_parameters, override, with_defaults
from hzd_ros.robot_view import RobotView
from hzd_ros.startup import run_managed_node
from rcl_interfaces.msg import SetParametersResult
from rclpy.lifecycle import LifecycleState, TransitionCallbackReturn
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64, Header, String, UInt32
from std_srvs.srv import Trigger

from hzd_controller.exact_gaits import ExactSpeedGaits
from hzd_controller.hardware_factory import (
    controller_model_file,
    hardware_for,
    load_robot,
    make_hardware,
    robot_description,
    robot_file_defaults,
    robot_settings,
)
from hzd_controller.loop_process import ControlProcess, ControlProcessError, ControlProcessGone, LoopSpec
from hzd_controller.parameters import BY_NAME, PARAMETERS
from hzd_core.control import ControllerConfig, GaitTracker
from hzd_core.control.config import controller_model
from hzd_core.gait import Gait
from hzd_core.gait_blend import (
    SpeedCommand,
    SpeedGaitError,
    SpeedGaits,
    SpeedRegulator,
    SpeedSchedule,
    gait_speed,
    next_step,
)
from hzd_core.gait_model_check import check_on_model
from hzd_core.trajopt import speed_library
from hzd_interfaces.msg import Gait as GaitMessage
from hzd_planner.conversions import msg_to_gait

__all__ = ["ControllerNode", "main", "make_hardware"]

SAMPLE_QOS = QoSProfile(depth=100, reliability=ReliabilityPolicy.BEST_EFFORT)
STEP_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
PUBLISH_INTERVAL = 0.002     # s between drains of the control process's sample ring
VIEW_INTERVAL = 0.008        # s between tf / odometry messages (125 Hz: at least 100 Hz whatever the jitter)
# Telemetry yields the CPU to everything else (the loop is SCHED_FIFO in its own process; a simulator or
# the robot's other software at normal priority should not wait for 2000 publishes a second).
PUBLISHER_NICE = 5
SPEED_INTERVAL = 0.02       # s between looks for a footstrike or a new speed command (a step is ~0.4 s)
SPEED_HISTORY = 16          # steps of measured speed reported on /diagnostics
WARNING_THROTTLE = 5.0      # s between two warnings about bad speed commands
LEVELS = {"walking": DiagnosticStatus.OK, "waiting": DiagnosticStatus.WARN, "damping": DiagnosticStatus.ERROR}


class ControllerNode(ManagedNode):
    """A managed node: configure loads the gait and starts the control process with the hardware
    configured (sockets open, nothing commanded); activate enables the hardware and starts the loop;
    deactivate stops the loop and disables the drives; cleanup ends the control process. With
    ``autostart`` (default) the node configures and activates itself at start."""

    def __init__(self, **node_options):
        super().__init__("controller", **node_options)
        self.parameters = self._declare_parameters()
        p = self.parameters
        self.hardware_kind = p["hardware"]
        # unique per robot: two controllers in one graph (namespaces /r1, /r2) never look like one
        self.hardware_id = f"{p['hardware']}@{p['board_host']}:{p['board_port']}"
        self.period = p["period"]
        self.control: ControlProcess | None = None
        self.gait_file = p["gait_file"]
        self.robot = ""
        self._gait: Gait | None = None       # the gait_file's gait (after configure)
        self.robot_model_file = None
        self.pending_gait_file = ""
        self.last_gait_error = ""

        self._state_publisher = self.create_publisher(JointState, "controller/state", SAMPLE_QOS)
        self._command_publisher = self.create_publisher(JointState, "controller/command", SAMPLE_QOS)
        self._joint_state_publisher = self.create_publisher(JointState, "joint_states", 10)
        self._step_publisher = self.create_publisher(UInt32, "controller/step_count", STEP_QOS)
        self._diagnostics_publisher = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self.create_subscription(String, "controller/gait_file", self._on_gait_file, 10)
        self.create_subscription(GaitMessage, "controller/gait", self._on_gait_message, 10)
        self._speed = SpeedSteering()
        self._exact = ExactSpeedGaits(self, p["planner_action"], lambda: self._speed.gaits, self._adopt_exact_gait)
        self.create_subscription(Twist, "cmd_vel", self._on_cmd_vel, 10)
        self.create_subscription(Float64, "cmd_step_length", self._on_step_length, 10)
        self.create_timer(SPEED_INTERVAL, self._steer_speed)
        self.create_service(Trigger, "controller/reset", self._on_reset)
        self.create_timer(1.0 / p["diagnostics_rate"], self._publish_diagnostics)

        self._state_message = JointState()
        self._command_message = JointState()
        self._published_steps = -1
        self._last_strike = None        # (steps, hip x, stamp) at the latest footstrike
        self._published = 0
        self._view: RobotView | None = None          # robot_description, tf, odometry (after configure)
        self._view_stamp = -1.0
        self.publish_errors = 0
        self.last_publish_error = ""
        self._stop_publishing = threading.Event()
        self._publisher_thread = threading.Thread(target=self._publish_samples, name="hzd-publisher", daemon=True)
        self._publisher_thread.start()
        self._monotonic_to_ros_ns = self.get_clock().now().nanoseconds - time.monotonic_ns()

    # ------------------------------------------------------------------ lifecycle transitions
    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        try:
            self.control = self._control_process()
            self.control.start()
            self._configure_speed(self._gait)
        except (ValueError, OSError) as error:      # a bad gait or model, a port in use: say so, stay unconfigured
            self.last_transition_error = f"{type(error).__name__}: {error}"
            self.get_logger().error(f"configure failed: {self.last_transition_error}")
            self.release()
            return TransitionCallbackReturn.FAILURE
        self.get_logger().info(f"configured: {self.hardware_kind} hardware, gait {self.gait_file} "
                               f"(control process {self.control.pid})")
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        try:
            self.control.activate()
        except (ControlProcessGone, ControlProcessError, TimeoutError) as error:
            self.last_transition_error = f"{type(error).__name__}: {error}"
            self.get_logger().error(f"activate failed: {self.last_transition_error}")
            return TransitionCallbackReturn.FAILURE
        self.get_logger().info(
            f"controlling {self.hardware_kind} hardware at {1.0 / self.period:.0f} Hz with gait {self.gait_file}")
        return super().on_activate(state)

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        try:
            self.control.deactivate()
        except (ControlProcessGone, ControlProcessError, TimeoutError) as error:
            self.get_logger().error(f"deactivate: {error} (the board's own watchdog stops the drives)")
        return super().on_deactivate(state)

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.release()
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.release()
        return TransitionCallbackReturn.SUCCESS

    def _control_process(self) -> ControlProcess:
        p = self.parameters
        if not p["gait_file"]:
            raise ValueError("parameter gait_file is required (a gait YAML file)")
        robot_file = load_robot(p["robot_file"], p["robot_model"])    # registered before its gait is read
        gait = Gait.load(p["gait_file"])
        tracker = GaitTracker.from_gait(gait)
        # Safety ranges and torque limits: from this controller's robot model, never from the gait's file.
        model, self.robot_model_file = controller_model(gait, controller_model_file(robot_file, gait, p["robot_model"]))
        check_on_model(gait, self.robot_model_file)      # the gait agrees with itself on this controller's model
        config = ControllerConfig.for_tracker(
            tracker, model=model, kp=p["kp"], kd=p["kd"], kd_damping=p["kd_damping"], feedforward=p["feedforward"],
            stale_timeout=p["stale_timeout"], blend_fraction=p["blend_fraction"],
            filter_reference=p["filter_reference"], initial_stance=p["initial_stance"],
            contact_min_phase=p["contact_min_phase"], phase_overshoot=p["phase_overshoot"],
            **robot_settings(gait),
        )
        self.robot, self._gait = gait.robot, gait
        self.hardware_kind = hardware_for(p["hardware"], gait)
        self.hardware_id = f"{self.hardware_kind}@{p['board_host']}:{p['board_port']}"
        if self._view is None:                       # the robot cannot change: gait_file is read-only
            urdf, base_link = robot_description(gait, str(self.robot_model_file))
            self._view = RobotView(self, urdf, gait.coordinates, base_link=base_link,
                                   frame_prefix=frame_prefix(p["frame_prefix"], self.get_namespace()))
            self._joint_columns = [list(gait.coordinates).index(name) for name in gait.actuated]
        self._state_message = JointState(name=list(gait.coordinates))
        self._command_message = JointState(name=list(gait.actuated))
        self._joint_state_message = JointState(name=list(gait.actuated))
        # The loop, the controller and the hardware interface run in a process of their own (see
        # hzd_controller.loop_process): nothing this process does with the GIL can delay a tick.
        return ControlProcess(LoopSpec(
            gait=gait, config=config, hardware=self.hardware_kind,
            hardware_options={"board_host": p["board_host"], "board_port": p["board_port"],
                              "local_port": p["local_port"], "model_file": str(self.robot_model_file)},
            period=p["period"], busy_wait=p["busy_wait"], state_wait=p["state_wait"],
            phase_lead=p["phase_lead"],
            realtime_priority=p["realtime_priority"],
            gil_switch_interval=p["gil_switch_interval"], cpu=p["control_cpu"], tick=p["tick"],
        ))

    def release(self) -> None:
        """End the control process: its loop stops and the drives are disabled on its way out."""
        control, self.control = self.control, None
        if control is not None:
            control.stop()

    def _declare_parameters(self) -> dict:
        """Declare every parameter of the table with its descriptor; the checked values by name. A robot file's
        ``controller`` gains are the defaults of kp, kd and blend_fraction (a ``-p`` or params file still wins)."""
        defaults = robot_file_defaults(override(self, "robot_file", ""))
        values = declare_parameters(self, with_defaults(PARAMETERS, defaults))
        if defaults:
            self.get_logger().info(f"controller defaults from the robot file: {defaults}")
        check_control_cpu(values["control_cpu"])
        self.add_on_set_parameters_callback(self._on_set_parameters)
        return values

    def _on_set_parameters(self, parameters) -> SetParametersResult:
        """Runtime changes: only the gains, validated, then applied to the running loop."""
        gains, refused = check_changes(parameters, BY_NAME)
        if refused:
            return SetParametersResult(successful=False, reason=refused)
        if gains:
            try:
                if self.control is not None:          # else: taken at the next configure
                    self.control.set_gains(**gains)
            except (ControlProcessGone, ControlProcessError, TimeoutError) as error:
                return SetParametersResult(successful=False, reason=f"not applied: {error}")
            self.parameters.update(gains)
            self.get_logger().info(f"gains changed: {gains}")
        return SetParametersResult(successful=True)

    def stop(self) -> None:
        """The control process first (loop stopped, hardware at zero), then the publisher thread."""
        try:
            self.release()
        finally:
            self._stop_publishing.set()
            if self._publisher_thread.is_alive() and self._publisher_thread is not threading.current_thread():
                self._publisher_thread.join(2.0)

    # ------------------------------------------------------------------ full-rate topics
    def _publish_samples(self) -> None:
        _lower_this_threads_priority(PUBLISHER_NICE)
        while not self._stop_publishing.wait(PUBLISH_INTERVAL) and self.context.ok():
            self._drain()
        if self.context.ok():
            self._drain()

    def _drain(self) -> None:
        control = self.control
        ring = control.ring if control is not None else None
        if ring is None:
            return
        for sample in ring.read_new():
            try:
                self._publish_sample(sample)
            except Exception as error:  # noqa: BLE001 -- a failed publish loses one sample, not the thread
                if not self.context.ok():
                    return          # shutting down (SIGINT shuts the context down before we stop)
                self.publish_errors += 1
                self.last_publish_error = f"{type(error).__name__}: {error}"

    def _publish_sample(self, info) -> None:
        stamp = self._ros_time(info.stamp)
        if info.q is not None:
            message = self._state_message
            message.header.stamp = stamp
            message.position = _doubles(info.q)
            message.velocity = _doubles(info.dq)
            self._state_publisher.publish(message)
            if info.stamp - self._view_stamp >= VIEW_INTERVAL and self._view is not None:
                self._view_stamp = info.stamp
                self._view.publish(stamp, info.q, info.dq)
                self._publish_joint_states(stamp, info)
        message = self._command_message
        message.header.stamp = stamp
        message.position = _doubles(info.position)
        message.velocity = _doubles(info.velocity)
        message.effort = _doubles(info.torque)
        self._command_publisher.publish(message)
        self._published += 1
        if info.steps != self._published_steps:
            if info.q is not None:
                self._note_footstrike(info)
            self._published_steps = info.steps
            self._step_publisher.publish(UInt32(data=info.steps))

    def _publish_joint_states(self, stamp: Time, info) -> None:
        """The actuated joints for robot_state_publisher, RViz and Foxglove: measured position and
        velocity, effort = the torque written (N m)."""
        columns = self._joint_columns
        message = self._joint_state_message
        message.header.stamp = stamp
        message.position = _doubles(info.q[columns])
        message.velocity = _doubles(info.dq[columns])
        message.effort = _doubles(info.torque)
        self._joint_state_publisher.publish(message)

    def _ros_time(self, monotonic_seconds: float) -> Time:
        nanoseconds = int(monotonic_seconds * 1e9) + self._monotonic_to_ros_ns
        return Time(sec=nanoseconds // 1_000_000_000, nanosec=nanoseconds % 1_000_000_000)

    # ------------------------------------------------------------------ steering
    def _on_gait_file(self, message: String) -> None:
        self._request_gait(message.data, lambda: Gait.load(message.data))

    def _on_gait_message(self, message) -> None:
        label = f"hzd_interfaces/Gait message ({message.robot}, w1={message.w1:g}, w2={message.w2:g})"
        self._request_gait(label, lambda: msg_to_gait(message))

    def _request_gait(self, label: str, make_gait, announce: bool = True) -> bool:
        """Check the gait and hand it to the control process for the next footstrike; False if refused.
        ``announce``: log the request (speed commands log the take-over instead: they may request 50 a second)."""
        try:
            gait = make_gait()
            GaitTracker.from_gait(gait)            # refuse a bad gait here, before it reaches the control process
            controller_model(gait, self.robot_model_file)     # planned on this controller's model, or refused
            check_on_model(gait, self.robot_model_file)       # and agrees with itself on that model
            if gait.robot != self.robot:
                raise ValueError(f"the gait is for {gait.robot!r}, this controller drives {self.robot!r}")
            if self.control is None:
                raise ValueError("the controller is not configured")
            self.control.request_gait(gait)
        except Exception as error:  # noqa: BLE001 -- any bad gait is reported, the current gait goes on
            self.last_gait_error = f"{label}: {type(error).__name__}: {error}"
            self.get_logger().error(f"gait switch refused: {self.last_gait_error}")
            return False
        self.pending_gait_file, self.last_gait_error = label, ""
        if announce:
            self.get_logger().info(f"gait {label} will take over at the next footstrike")
        return True

    # ------------------------------------------------------------------ speed commands
    def _configure_speed(self, gait: Gait) -> None:
        """The speed library's gaits, each checked as a requested gait is; cmd_vel disabled (said) without."""
        speed = self._speed
        speed.reset()
        setting = self.parameters["speed_library"].strip()
        path = speed_library.library_file(gait.robot) if not setting else setting
        if setting.lower() == "off" or (not setting and not path.exists()):
            speed.status = "off (speed_library)" if setting else f"none packaged for {gait.robot}"
            self.get_logger().info(f"cmd_vel disabled: speed library {speed.status}")
            return
        try:
            running = gait_speed(gait)          # first: a gait without a speed needs no library built
            # the wearer's gaits: the exoskeleton's model is the exoskeleton plus the gait's wearer
            wearer = speed_library.gait_wearer(gait)
            gaits = SpeedGaits.from_gaits(speed_library.load_speed_gaits(gait.robot, path, wearer=wearer))
            for entry in gaits.gaits:
                controller_model(entry, self.robot_model_file)
                check_on_model(entry, self.robot_model_file)
        except (ValueError, RuntimeError) as error:     # LibraryError, SpeedGaitError; IPOPT's RuntimeError
            speed.status = f"refused: {error}"
            self.get_logger().error(f"cmd_vel disabled: speed library {path}: {error}")
            return
        carry = self.parameters["speed_step_carry"]
        carry = speed_library.step_carry(gait.robot) if carry < 0 else carry
        speed.enable(gaits, running, self.parameters["max_speed_change_per_step"], carry,
                     self.parameters["max_speed_correction"])
        speed.status = f"{path}: {len(gaits.speeds)} gaits, {gaits.low:g}-{gaits.high:g} m/s"
        self.get_logger().info(f"cmd_vel: speed library {speed.status}")

    def _on_cmd_vel(self, message: Twist) -> None:
        linear, angular = message.linear, message.angular
        self._offer_speed("cmd_vel", lambda command: command.offer(
            linear.x, (linear.y, linear.z, angular.x, angular.y, angular.z)))

    def _on_step_length(self, message: Float64) -> None:
        """A step length (m) is the speed of the library's gait with that step (SpeedGaits.speed_for_step_length)."""
        length, speed = float(message.data), self._speed
        if speed.command is not None and math.isfinite(length):
            speed.step_length_raw = length
            try:
                shortest, longest = speed.gaits.step_length_range()
                speed.command.counts["clamped"] += not shortest <= length <= longest
                length = speed.gaits.speed_for_step_length(length)
            except SpeedGaitError as error:
                speed.last_error = str(error)
                self.get_logger().warning(f"cmd_step_length ignored: {error}", throttle_duration_sec=WARNING_THROTTLE)
                return
        self._offer_speed("cmd_step_length", lambda command: command.offer(length))

    def _offer_speed(self, topic: str, offer) -> None:
        command = self._speed.command
        if command is None:
            self._speed.disabled_commands += 1
            self.get_logger().warning(f"{topic} ignored: speed library {self._speed.status}",
                                      throttle_duration_sec=WARNING_THROTTLE)
            return
        before = command.speed
        warning = offer(command)
        if warning is not None:
            self.get_logger().warning(f"{topic}: {warning}", throttle_duration_sec=WARNING_THROTTLE)
        if command.speed != before:
            self._speed.command_step = self._published_steps
            self._exact.want(command.speed)

    def _adopt_exact_gait(self, gait: Gait) -> None:
        """The planner's gait for a commanded speed, checked as a requested gait is, as a library entry."""
        controller_model(gait, self.robot_model_file)
        check_on_model(gait, self.robot_model_file)
        self._speed.gaits = self._speed.gaits.with_gait(gait)

    def _steer_speed(self) -> None:
        """After a footstrike or a new command: note a take-over, request the next step's gait if it changes."""
        speed, control = self._speed, self.control
        if speed.schedule is None or control is None or not control.active:
            return
        seen = (self._published_steps, speed.command.speed)
        if seen == speed.seen:
            return
        try:
            snapshot = control.snapshot()
        except (ControlProcessGone, ControlProcessError, TimeoutError):
            return              # the diagnostics report the control process
        speed.seen = seen
        schedule = speed.schedule
        reference = schedule.running
        if schedule.observe(snapshot["steps"], snapshot["gait_switches"], snapshot["gait_pending"]):
            speed.source = speed.pending_source
            if schedule.running != reference:       # not a regulator's correction: those come every step
                self.get_logger().info(f"the {schedule.running:.3f} m/s gait took over at footstrike "
                                       f"{schedule.took_over_step}")
        start = time.perf_counter()
        chosen = next_step(schedule, speed.gaits, speed.command.speed, speed.measured(snapshot["steps"]))
        if chosen is None:
            return
        speed.blend_seconds = time.perf_counter() - start
        if chosen.refused:
            speed.blend_errors += 1
            speed.last_error = chosen.refused
            self.get_logger().warning(f"{chosen.refused}; walking the nearest library gait instead",
                                      throttle_duration_sec=WARNING_THROTTLE)
        gait = chosen.gait
        if self._request_gait(f"speed {chosen.step.gait:.3f} m/s", lambda: gait, announce=False):
            schedule.requested(chosen.step, snapshot["gait_switches"])
            speed.pending_source = "entry" if any(gait is entry for entry in speed.gaits.gaits) else "blend"

    def _note_footstrike(self, info) -> None:
        """The mean forward speed over the step that just ended (publisher thread): of ``q[0]``, the measured
        state's first coordinate, the floating base's world x (AMBER's hip on the boom, the exoskeleton's
        pelvis from its bridge), before any relabelling, so it grows step after step on either stance leg."""
        previous, self._last_strike = self._last_strike, (info.steps, float(info.q[0]), info.stamp)
        if previous is not None and info.steps == previous[0] + 1 and info.stamp > previous[2]:
            self._speed.history.append((int(info.steps), (float(info.q[0]) - previous[1]) / (info.stamp - previous[2])))

    def _on_reset(self, request, response):
        try:
            if self.control is None:
                raise ControlProcessGone("the controller is not configured")
            before = self.control.reset()
        except (ControlProcessGone, ControlProcessError, TimeoutError) as error:
            response.success, response.message = False, f"reset refused: {error}"
            return response
        response.message = f"was {before['mode']}" + (f" ({before['reason']})" if before["reason"] else "")
        response.success = True
        self.get_logger().info(f"reset requested, {response.message}")
        return response

    # ------------------------------------------------------------------ diagnostics
    def _publish_diagnostics(self) -> None:
        control = self.control
        if control is None:
            state = "unconfigured" + (f" (last error: {self.last_transition_error})" if self.last_transition_error
                                      else "")
            self._publish_status(DiagnosticStatus.WARN, state, {"mode": "unconfigured"})
            return
        if not control.active:
            self._publish_status(DiagnosticStatus.WARN, "inactive: configured, drives disabled", {"mode": "inactive"})
            return
        try:
            snapshot = control.snapshot()
        except (ControlProcessGone, ControlProcessError, TimeoutError) as error:
            self._publish_status(DiagnosticStatus.ERROR, f"control process: {error}",
                                 {"mode": "control process gone", "control_process_exit_code": control.exitcode})
            return
        stats = snapshot["loop"]
        if self.pending_gait_file and not snapshot["gait_pending"]:
            self.gait_file, self.pending_gait_file = self.pending_gait_file, ""
        ring = control.ring
        values = {
            "mode": snapshot["mode"], "reason": snapshot["reason"], "stance_foot": snapshot["stance_foot"],
            "steps": snapshot["steps"], "phase": f"{snapshot['tau']:.4f}",
            "last_impact_phase": f"{snapshot['last_impact_phase']:.4f}",
            "gait_file": self.gait_file, "pending_gait_file": self.pending_gait_file,
            "gait_switches": snapshot["gait_switches"], "last_gait_error": self.last_gait_error,
            "ticks": stats["ticks"], "overruns": stats["overruns"], "skipped_ticks": stats["skipped"],
            "phase_shifts": stats["phase_shifts"], "median_lead_us": f"{stats['median_lead'] * 1e6:.0f}",
            "state_waits": stats["state_waits"], "state_waits_answered": stats["state_waits_answered"],
            "tick_errors": stats["errors"], "last_tick_error": stats["last_error"],
            "scheduling": snapshot["scheduling"], "tick": snapshot["tick"], "control_process": control.pid,
            "period_p50_ms": f"{stats['period_p50'] * 1e3:.4f}", "period_p99_ms": f"{stats['period_p99'] * 1e3:.4f}",
            "period_max_ms": f"{stats['period_max'] * 1e3:.4f}",
            "compute_p50_us": f"{stats['compute_p50'] * 1e6:.1f}",
            "compute_p99_us": f"{stats['compute_p99'] * 1e6:.1f}",
            "compute_max_us": f"{stats['compute_max'] * 1e6:.1f}",
            "late_p50_us": f"{stats['late_p50'] * 1e6:.1f}", "late_p99_us": f"{stats['late_p99'] * 1e6:.1f}",
            **{f"{phase}_p{q}_us": f"{stats[f'phase_p{q}'][phase] * 1e6:.1f}"
               for phase in stats["phase_p50"] for q in (50, 99)},
            **{key: str(value) for key, value in snapshot.get("collector", {}).items()},
            "publish_errors": self.publish_errors, "last_publish_error": self.last_publish_error,
            "samples_published": self._published, "samples_dropped": ring.lost if ring is not None else 0,
            **self._speed.values(self.count_publishers("cmd_vel")), **self._exact.values(),
        }
        for name, value in snapshot["driver"].items():
            values[f"driver.{name}"] = value
        mode = snapshot["mode"]
        self._publish_status(LEVELS[mode], mode + (f": {snapshot['reason']}" if snapshot["reason"] else ""), values)

    def _publish_status(self, level, message: str, values: dict) -> None:
        status = DiagnosticStatus(
            level=level, name=f"{self.get_fully_qualified_name()}: control loop", hardware_id=self.hardware_id,
            message=message,
            values=[KeyValue(key=key, value=str(value)) for key, value in values.items()],
        )
        self._diagnostics_publisher.publish(DiagnosticArray(header=_header(self), status=[status]))


class SpeedSteering:
    """What the node keeps of speed commands: the library's gaits, the command, the schedule, what was done."""

    def __init__(self):
        self.status = "not configured"
        self.disabled_commands = 0
        self.history: deque = deque(maxlen=SPEED_HISTORY)     # (step count at its end, measured speed)
        self.reset()

    def reset(self) -> None:
        self.gaits: SpeedGaits | None = None
        self.command: SpeedCommand | None = None
        self.schedule: SpeedSchedule | None = None
        self.seen = None                # (steps, commanded speed) at the last look
        self.command_step = None        # step count when the command in force arrived
        self.step_length_raw = None     # the latest finite cmd_step_length (m)
        self.pending_source = self.source = ""      # "entry" or "blend": what the requested / walked gait is
        self.blend_errors, self.last_error, self.blend_seconds = 0, "", float("nan")

    def enable(self, gaits: SpeedGaits, running: float, max_change: float, carry: float,
               max_correction: float) -> None:
        self.gaits, self.command = gaits, SpeedCommand(gaits.low, gaits.high)
        regulator = SpeedRegulator(carry, max_correction, gaits.low, gaits.high) if carry > 0 else None
        self.schedule = SpeedSchedule(running=running, max_change=max_change, regulator=regulator)

    def measured(self, steps: int) -> tuple[int, float] | None:
        """(steps, mean speed) of the step that ended at footstrike ``steps``, if it was measured."""
        latest = self.history[-1] if self.history else None
        return latest if latest is not None and latest[0] == steps else None

    def values(self, publishers: int) -> dict:
        values = {"speed_library": self.status, "cmd_vel_publishers": publishers,
                  "cmd_vel_ignored_disabled": self.disabled_commands,
                  "speed_step_history": json.dumps([[step, round(v, 4)] for step, v in list(self.history)])}
        if self.command is None:
            return values
        command, schedule = self.command, self.schedule
        values.update({f"cmd_vel_{key}": count for key, count in command.counts.items()})
        values.update({
            "speed_commanded": _optional(command.speed), "speed_requested_raw": _optional(command.raw),
            "speed_range_low": f"{self.gaits.low:.4f}", "speed_range_high": f"{self.gaits.high:.4f}",
            "speed_command_step": _optional(self.command_step),
            "step_length_commanded": _optional(self.step_length_raw), "speed_gait": f"{schedule.running:.4f}",
            "speed_gait_walked": f"{schedule.running_gait:.4f}", "speed_gait_source": self.source,
            "speed_step_carry": f"{schedule.regulator.carry:.2f}" if schedule.regulator else "off",
            "speed_gait_pending": _optional(schedule.pending and schedule.pending.reference),
            "speed_gait_pending_walked": _optional(schedule.pending and schedule.pending.gait),
            "speed_gait_step": _optional(schedule.took_over_step),
            "speed_blend_ms": f"{self.blend_seconds * 1e3:.2f}", "speed_blend_errors": self.blend_errors,
            "speed_last_error": self.last_error})
        return values


def _optional(value) -> str:
    if value is None:
        return ""
    return f"{value:.4f}" if isinstance(value, float) else str(value)


def frame_prefix(parameter: str, namespace: str) -> str:
    """``auto``: the namespace as a frame prefix (``/r1`` -> ``r1/``; ``/`` -> none); else the parameter."""
    if parameter != "auto":
        return parameter
    stripped = namespace.strip("/")
    return f"{stripped}/" if stripped else ""


def check_control_cpu(cpu: int) -> None:
    """The CPU range of the parameter table is static; the CPUs this process may run on are not."""
    allowed = sorted(os.sched_getaffinity(0))
    if cpu >= 0 and cpu not in allowed:
        raise ValueError(f"control_cpu {cpu} is not a CPU this process may run on (allowed: {allowed}; "
                         "-1: not pinned)")


def _lower_this_threads_priority(nice: int) -> None:
    """Linux: a thread is a schedulable task of its own, so its nice value can differ from the process's."""
    try:
        os.setpriority(os.PRIO_PROCESS, threading.get_native_id(), nice)
    except (AttributeError, OSError):
        pass


def _header(node: Node) -> Header:
    return Header(stamp=node.get_clock().now().to_msg())


def _doubles(values: np.ndarray) -> array:
    out = array("d")
    out.frombytes(np.ascontiguousarray(values, dtype=float).tobytes())
    return out


def main(args=None) -> int:
    return run_managed_node("controller_node", ControllerNode, args=args, specs=PARAMETERS,
                            summary="the 1 kHz HZD controller (gait_file is required)")


if __name__ == "__main__":
    sys.exit(main())
