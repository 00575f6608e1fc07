"""The demo: plan a robust gait, serve it, walk it in closed loop, log it and plot it.

Starts, as separate processes: the planner node, the MCAP recorder, the simulated robot (MuJoCo
behind its low-level UDP protocol: AMBER-3M's motor boards, or the Atalante exoskeleton's motor
drivers) and the controller node (which runs the robot's UDP driver in its own process,
ros2_control style: no DDS hop per 1 kHz tick). Requests the gait over the ``plan_gait`` service,
walks until ``--steps`` footstrikes (or a fall, or the time cap), stops everything, runs the
analysis and prints a summary.

While it walks, the demo steers the robot with a speed profile on ``cmd_vel`` (geometry_msgs/Twist,
linear.x in m/s): each speed held for ``--steps-per-speed`` footstrikes after a lead-in on the planned
gait, the walk lengthened to cover the profile. The controller takes each speed's gait from its speed
library at the next footstrike; where it reports cmd_vel disabled (no library for the robot), the demo
says so and walks the planned gait. AMBER-3M walks 0.35 -> 0.6 -> 0.45 m/s by default, the exoskeleton its
planned gait (``--speed-profile range``: fractions of its library's range); ``--speed-profile none`` walks the
planned gait without commands.

    python -m hzd_bringup.demo --steps 20 --w1 1 --w2 1 --out out/demo
    python -m hzd_bringup.demo --speed-profile 0.45,0.6,0.45 --steps-per-speed 8
    python -m hzd_bringup.demo --robot atalante --speed-profile range --steps-per-speed 6
    python -m hzd_bringup.demo --robot atalante --steps 10 [--subject 1.75,70] --out out/demo_exo
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import rclpy
from action_msgs.msg import GoalStatus
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Twist
from rclpy.action import ActionClient
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import UInt32

from hzd_bringup.launch_cli import launch_file
from hzd_bringup.launch_files import LaunchedProcess, load
from hzd_bringup.processes import ProcessGroup, python_module
from hzd_core import robots
from hzd_core.flat_foot.mujoco import FALL_COM_HEIGHT
from hzd_core.sim.served import board_priority
from hzd_core.udp import free_udp_port
from hzd_interfaces.action import PlanGait as PlanGaitAction
from hzd_logging import speed_steps
from hzd_planner.conversions import msg_to_gait

RANGE_PROFILE = (0.25, 0.75, 0.5)      # --speed-profile range: of the speed range the controller reports
# Footstrikes on the planned gait before the first command: the walk has left its start-up transient.
LEAD_IN_STEPS = 2
# The controller's rate limit spreads a 0.25 m/s change over three steps and the robot then settles onto the
# gait's orbit over about three more (tests/test_speed_commands.py measured 5-6 steps to within 5 %): 10
# footstrikes per speed leave a few steps at speed.
STEPS_PER_SPEED = 10
STACK = ("planner", "recorder", "controller")       # the launch file's processes by label; the other is the simulator


def demo_robots() -> tuple[str, ...]:
    """The robots whose descriptor gives the demo's settings, sorted."""
    return tuple(name for name in robots.robot_names() if robots.robot(name).demo)


def demo_settings(robot: str) -> dict:
    """The demo's settings for ``robot``, as its descriptor gives them: the default ``weights``, the ``launch``
    file of its simulation stack (the controller's hardware, gains and stale-state limit, and the simulator, are
    the launch file's), its simulator's ``port_argument``, its ``name``, its default ``speed_profile`` (None:
    none), whether its simulator takes a terrain (``terrains``) and whether a fall is told by the simulator's COM
    height (``fall_by_com_height``)."""
    return dict(robots.load_reference(robots.robot(robot).demo))


def wearer_robots() -> tuple[str, ...]:
    """The demo's robots whose gaits carry a wearer (``--subject``)."""
    return tuple(name for name in demo_robots() if robots.robot(name).wearers)


LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)


@dataclass
class WalkMonitor:
    """What the demo watches while the robot walks: step count and the controller's diagnostics."""

    steps: int = 0
    diagnostics: dict = field(default_factory=dict)
    records: list = field(default_factory=list)     # every diagnostics of the controller: take-overs, speeds
    lock: threading.Lock = field(default_factory=threading.Lock)

    def on_steps(self, message: UInt32) -> None:
        with self.lock:
            self.steps = message.data

    def on_diagnostics(self, message: DiagnosticArray) -> None:
        for status in message.status:
            if "controller" in status.name:
                with self.lock:
                    self.diagnostics = {item.key: item.value for item in status.values}
                    self.records.append(self.diagnostics)

    def snapshot(self) -> tuple[int, dict]:
        with self.lock:
            return self.steps, dict(self.diagnostics)

    def history(self) -> list[dict]:
        with self.lock:
            return list(self.records)


@dataclass(frozen=True)
class SpeedProfile:
    """Forward speeds (m/s) to command on cmd_vel, each for ``steps_per_speed`` footstrikes after the lead-in;
    ``relative``: the speeds are fractions of the range the controller's speed library covers."""

    speeds: tuple[float, ...]
    steps_per_speed: int = STEPS_PER_SPEED
    relative: bool = False
    lead_in: int = LEAD_IN_STEPS

    @property
    def steps(self) -> int:
        """The footstrikes the profile needs."""
        return self.lead_in + len(self.speeds) * self.steps_per_speed

    def speed_for(self, count: int) -> float | None:
        """The speed to command from footstrike ``count`` on (None during the lead-in)."""
        if count < self.lead_in:
            return None
        return self.speeds[min((count - self.lead_in) // self.steps_per_speed, len(self.speeds) - 1)]

    def within(self, low: float, high: float) -> SpeedProfile:
        """The profile in m/s for a library covering ``low``-``high`` m/s."""
        if not self.relative:
            return self
        speeds = tuple(round(low + fraction * (high - low), 3) for fraction in self.speeds)
        return SpeedProfile(speeds, self.steps_per_speed, lead_in=self.lead_in)


class SpeedSteering:
    """Sends the speed profile on cmd_vel as the footstrikes come, once the controller's diagnostics say that
    it follows cmd_vel (a speed range); says so and sends nothing where they say cmd_vel is disabled."""

    def __init__(self, node: Node, profile: SpeedProfile):
        self.publisher = node.create_publisher(Twist, "/cmd_vel", 10)
        self.profile = profile
        self.enabled: bool | None = None          # None: the controller has not said yet
        self.disabled_reason = ""
        self.sent: list[tuple[int, float]] = []   # (footstrike count, speed) of every command sent
        self._shown: float | None = None     # the speed of the last take-over said

    def steps(self, requested: int) -> int:
        """The walk's length: long enough for the profile, unless cmd_vel turned out to be disabled."""
        return requested if self.enabled is False else max(requested, self.profile.steps)

    def on_step(self, count: int, diagnostics: dict) -> None:
        """At each new footstrike count: find out whether cmd_vel is followed, then (re)send the profile's speed
        (cmd_vel is a stream: a command lost on the way is sent again at the next footstrike)."""
        if self.enabled is None and count >= self.profile.lead_in:
            self._check_controller(diagnostics)
        speed = self.profile.speed_for(count) if self.enabled else None
        if speed is None:
            return
        if not self.sent or self.sent[-1][1] != speed:
            print(f"  cmd_vel {speed:.3f} m/s at footstrike {count}", flush=True)
        message = Twist()
        message.linear.x = speed
        self.publisher.publish(message)
        self.sent.append((count, speed))

    def on_diagnostics(self, diagnostics: dict) -> None:
        """Say when a gait for another speed takes over (not the step-to-step corrections of one speed)."""
        step, speed = diagnostics.get("speed_gait_step"), diagnostics.get("speed_gait")
        if step and speed and (self._shown is None or abs(float(speed) - self._shown) > speed_steps.SAME_SPEED):
            print(f"  the {float(speed):.3f} m/s gait took over at footstrike {step}", flush=True)
            self._shown = float(speed)

    def _check_controller(self, diagnostics: dict) -> None:
        limits = speed_steps.speed_range([diagnostics])
        if limits is not None:
            self.enabled, self.profile = True, self.profile.within(*limits)
            outside = [speed for speed in self.profile.speeds if not limits[0] <= speed <= limits[1]]
            note = (f"; {', '.join(f'{v:g}' for v in outside)} m/s outside it: the controller clamps them"
                    if outside else "")
            print(f"  speed profile {' -> '.join(f'{v:g}' for v in self.profile.speeds)} m/s, "
                  f"{self.profile.steps_per_speed} footstrikes each (library {limits[0]:g}-{limits[1]:g} m/s{note})",
                  flush=True)
        elif "speed_library" in diagnostics:
            self.enabled = False
            self.disabled_reason = f"cmd_vel disabled: speed library {diagnostics['speed_library']}"
            print(f"  the controller reports {self.disabled_reason}: walking the planned gait", flush=True)

    def summary(self, records: list[dict]) -> dict:
        """What the profile did, by the controller's own per-step speeds and take-overs."""
        if not self.enabled:
            return {"cmd_vel": self.disabled_reason or "never checked (the walk ended before the lead-in)"}
        changes, measured = speed_steps.command_changes(self.sent), speed_steps.controller_history(records)
        rows = speed_steps.segments(changes, measured, speed_steps.take_overs(records),
                                    limits=speed_steps.speed_range(records))
        return {"cmd_vel": "followed", "speeds": list(self.profile.speeds),
                "steps_per_speed": self.profile.steps_per_speed, "commands": changes, "segments": rows,
                "controller_speeds": {str(step): speed for step, speed in sorted(measured.items())}}


def parse_args(argv):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=20,
                        help="footstrikes to walk (default 20; more where the speed profile needs them)")
    parser.add_argument("--robot", choices=demo_robots(), default=robots.DEFAULT_ROBOT)
    parser.add_argument("--w1", type=float, help="torque weight (default 1)")
    parser.add_argument("--w2", type=float, help="saltation weight (default 1 for AMBER-3M, 1e-3 for Atalante)")
    parser.add_argument("--kp", type=float, help="joint P gain override (default: the launch file's)")
    parser.add_argument("--kd", type=float, help="joint D gain override (default: the launch file's)")
    parser.add_argument("--subject", help="Atalante wearer HEIGHT,MASS (m, kg); default: the empty exoskeleton")
    parser.add_argument("--terrain", default="flat",
                        help="AMBER-3M sim terrain: flat | slope:DEG | step:H@X | rough:AMP:SEED (Atalante: flat)")
    parser.add_argument("--out", type=Path, default=Path("out/demo"), help="output folder (replaced)")
    parser.add_argument("--cache-dir", type=Path, help="planner cache (default ~/.cache/hzd/gaits)")
    parser.add_argument("--time-limit", type=float, default=120.0, help="s for the gait solve")
    parser.add_argument("--max-walk-time", type=float, default=60.0, help="s of walking before giving up")
    parser.add_argument("--realtime-priority", type=int, default=50,
                        help="SCHED_FIFO priority of the controller's 1 kHz loop where allowed (the simulated AMBER "
                             "board runs one below it); 0 = off")
    parser.add_argument("--realtime-cpu", type=int, default=default_realtime_cpu(),
                        help="the control process's CPU, shared with the simulated AMBER board (everything "
                             "else keeps the others); -1: not pinned. Default: the last CPU where there are two")
    parser.add_argument("--stale-timeout", type=float,
                        help="s: state older than this puts the controller into damping (default: the launch "
                             "file's: the controller's 5 ms for AMBER-3M, 50 ms for the simulated exoskeleton)")
    parser.add_argument("--controller-param", action="append", default=[], metavar="NAME:=VALUE",
                        help="any other controller_node parameter, e.g. --controller-param busy_wait:=0.0001 "
                             "(repeatable; the node checks names and ranges)")
    parser.add_argument("--speed-profile", metavar="V1,V2,...|range|none",
                        help="forward speeds (m/s) to command on cmd_vel in turn while walking; range: 1/4, 3/4 "
                             "and 1/2 of the speed range the controller's library covers; none: walk the planned gait. "
                             "Default: 0.35,0.6,0.45 for AMBER-3M, none for the exoskeleton")
    parser.add_argument("--steps-per-speed", type=int, default=STEPS_PER_SPEED,
                        help=f"footstrikes each speed of the profile is held (default {STEPS_PER_SPEED}); the walk "
                             f"starts with {LEAD_IN_STEPS} on the planned gait")
    parser.add_argument("--no-record", action="store_true", help="skip the MCAP recording and the analysis")
    parser.add_argument("--foxglove", type=int, nargs="?", const=8765, metavar="PORT",
                        help="also serve the run live to Foxglove on ws://127.0.0.1:PORT (default 8765)")
    args = parser.parse_args(argv)
    args.profile = speed_profile(parser, args)
    settings = demo_settings(args.robot)
    default_w1, default_w2 = settings["weights"]
    args.w1 = default_w1 if args.w1 is None else args.w1
    args.w2 = default_w2 if args.w2 is None else args.w2
    for setting in args.controller_param:
        if ":=" not in setting or not setting.split(":=", 1)[0]:
            parser.error(f"--controller-param takes NAME:=VALUE, got {setting!r}")
    if not settings["terrains"] and args.terrain != "flat":
        parser.error(f"the simulated {settings['name']} walks on flat ground only (--terrain flat)")
    args.subject_values = ()
    if args.subject:
        if args.robot not in wearer_robots():
            parser.error(f"--subject is for --robot {' or '.join(wearer_robots())}")
        try:
            args.subject_values = tuple(float(v) for v in args.subject.split(","))
        except ValueError:
            parser.error(f"--subject takes HEIGHT,MASS in m and kg, e.g. 1.75,70; got {args.subject!r}")
        if len(args.subject_values) != 2:
            parser.error(f"--subject takes HEIGHT,MASS in m and kg, e.g. 1.75,70; got {args.subject!r}")
    return args


def speed_profile(parser: argparse.ArgumentParser, args) -> SpeedProfile | None:
    """The --speed-profile and --steps-per-speed options as a profile (None: none); a bad one is a usage error."""
    if args.steps_per_speed < 1:
        parser.error(f"--steps-per-speed takes a positive number of footstrikes, got {args.steps_per_speed}")
    text = args.speed_profile
    if text is None:
        own = demo_settings(args.robot)["speed_profile"]
        return SpeedProfile(own, args.steps_per_speed) if own else None
    if text.strip().lower() == "none":
        return None
    if text.strip().lower() == "range":
        return SpeedProfile(RANGE_PROFILE, args.steps_per_speed, relative=True)
    try:
        speeds = tuple(float(value) for value in text.split(","))
    except ValueError:
        speeds = ()
    if not speeds or not all(math.isfinite(speed) and speed > 0 for speed in speeds):
        parser.error(f"--speed-profile takes forward speeds in m/s separated by commas, e.g. 0.35,0.6,0.45, "
                     f"or range, or none; got {text!r}")
    return SpeedProfile(speeds, args.steps_per_speed)


def default_realtime_cpu() -> int:
    """The last CPU this process may use, where there are two or more; else -1 (not pinned).

    The control process runs there, and a simulated board light enough to share it (AMBER's): when
    the virtual machine pauses that CPU both stop together, so the controller never sees its board
    fall silent while it runs (the stale-state trips of a board paused alone), and neither competes
    with the recorder or the planner.
    """
    cpus = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else []
    return cpus[-1] if len(cpus) >= 2 else -1


def request_gait(node: Node, args):
    """The gait over the planner's plan_gait action, with its progress printed every few seconds.
    Returns the action's result (success, message, from_cache, gait)."""
    client = ActionClient(node, PlanGaitAction, "plan_gait")
    if not client.wait_for_server(timeout_sec=60):
        raise RuntimeError("no plan_gait action server after 60 s")
    goal = PlanGaitAction.Goal(robot=args.robot, w1=args.w1, w2=args.w2, time_limit=args.time_limit)
    if args.subject_values:
        goal.subject_height, goal.subject_mass = args.subject_values
    shown = [0.0]

    def on_feedback(message) -> None:
        feedback = message.feedback
        if feedback.elapsed - shown[0] >= 5.0 or feedback.state in ("succeeded", "failed"):
            shown[0] = feedback.elapsed
            detail = f"iteration {feedback.iteration}" if feedback.iteration else f"{feedback.queue_position} ahead"
            print(f"   {feedback.state} {feedback.elapsed:.0f} s, {detail}", flush=True)

    sent = client.send_goal_async(goal, feedback_callback=on_feedback)
    rclpy.spin_until_future_complete(node, sent, timeout_sec=60)
    if not sent.done() or not sent.result().accepted:
        raise RuntimeError("the planner did not accept the gait goal")
    outcome = sent.result().get_result_async()
    rclpy.spin_until_future_complete(node, outcome, timeout_sec=args.time_limit * 3 + 60)
    if not outcome.done():
        raise RuntimeError(f"no gait from the planner within {args.time_limit * 3 + 60:.0f} s")
    result = outcome.result().result
    result.success = result.success and outcome.result().status == GoalStatus.STATUS_SUCCEEDED
    return result


def launch_stack(args, out: Path, board_port: int, driver_port: int) -> dict[str, LaunchedProcess]:
    """The robot's simulation launch file with this run's ports, files and overrides, by process label."""
    robot = demo_settings(args.robot)
    arguments = {"gait_file": out / "gait.yaml", robot["port_argument"]: board_port, "local_port": driver_port,
                 "bag": out / "bag"}
    if robot["terrains"]:
        arguments["terrain"] = args.terrain
    stack = {process.label: process for process in load(launch_file(robot["launch"]), arguments)}
    simulators = [label for label in stack if label not in STACK]
    if sorted(stack) != sorted([*STACK, *simulators]) or len(simulators) != 1:
        raise RuntimeError(f"{robot['launch']} must start {list(STACK)} and one simulator, it starts {list(stack)}")
    stack["sim"] = stack.pop(simulators[0])
    if args.cache_dir:
        stack["planner"].parameters["cache_dir"] = str(args.cache_dir)
    controller = stack["controller"].parameters
    overrides = {"kp": args.kp, "kd": args.kd, "stale_timeout": args.stale_timeout,
                 "realtime_priority": args.realtime_priority, "control_cpu": args.realtime_cpu}
    controller.update({name: str(float(value) if name in ("kp", "kd") else value)
                       for name, value in overrides.items() if value is not None})
    controller.update(dict(setting.split(":=", 1) for setting in args.controller_param))
    # Both simulators share the control process's CPU (--realtime-cpu) one SCHED_FIFO priority below the
    # controller, so a pause of that virtual CPU stops both instead of silencing the board alone.
    stack["sim"].arguments += ["--summary", str(out / "sim_summary.json"), "--cpu", str(args.realtime_cpu),
                               "--realtime-priority", str(board_priority(args.realtime_priority))]
    if args.subject:
        stack["sim"].arguments += ["--subject", args.subject]
    return stack


def walk(node: Node, monitor: WalkMonitor, group: ProcessGroup, watched, *, steps: int, max_time: float,
         steering: SpeedSteering | None = None) -> str:
    """Wait until the robot has walked ``steps`` steps (or the steps the speed profile needs, while ``steering``
    sends it); returns why the walk ended."""
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    started = time.monotonic()
    last_report = -1
    requested = steps
    try:
        while time.monotonic() - started < max_time:
            executor.spin_once(timeout_sec=0.1)
            done, diagnostics = monitor.snapshot()
            if steering is not None:
                steering.on_diagnostics(diagnostics)
            if done != last_report and done > 0:
                if steering is not None:
                    steering.on_step(done, diagnostics)
                    steps = steering.steps(requested)
                mode = diagnostics.get("mode", "?")
                print(f"  step {done}/{steps}  phase {diagnostics.get('phase', '?')}  mode {mode}")
                last_report = done
            if done >= steps:
                return "walked"
            if diagnostics.get("mode") == "damping":
                return f"controller fell back to damping: {diagnostics.get('reason', '')}"
            for process in watched:
                if not process.running:
                    return f"{process.name} exited early (see {process.log_path})"
        return f"time cap of {max_time:.0f} s reached"
    finally:
        executor.remove_node(node)


def main(argv=None) -> int:
    args = parse_args(sys.argv[1:] if argv is None else argv)
    out = args.out.resolve()
    shutil.rmtree(out, ignore_errors=True)
    (out / "logs").mkdir(parents=True)
    board_port, driver_port = free_udp_port(), free_udp_port()

    rclpy.init()
    node = Node("hzd_demo")
    monitor = WalkMonitor()
    node.create_subscription(UInt32, "/controller/step_count", monitor.on_steps, LATCHED)
    node.create_subscription(DiagnosticArray, "/diagnostics", monitor.on_diagnostics, 10)
    # before the recorder starts: it finds /cmd_vel with its publisher and records every command
    steering = SpeedSteering(node, args.profile) if args.profile is not None else None
    group = ProcessGroup(out / "logs")
    outcome, steps, diagnostics, start_x = "not started", 0, {}, 0.0
    try:
        stack = launch_stack(args, out, board_port, driver_port)
        print(f"== demo: starting the planner node ({demo_settings(args.robot)['launch']})")
        planner = group.start("planner", stack["planner"].argv())
        if not group.wait_for_log(planner, "serving /plan_gait", timeout=60):
            raise RuntimeError(f"the planner did not start:\n{planner.log()}")

        print(f"== demo: requesting the (w1, w2) = ({args.w1:g}, {args.w2:g}) gait (plan_gait action)")
        response = request_gait(node, args)
        print(f"   {response.message}")
        if not response.success:
            return 1
        gait = msg_to_gait(response.gait)
        start_x = float(gait.post_impact_q[0])
        gait.save(out / "gait.yaml")                     # where the launch file's gait_file points

        if not args.no_record:
            print("== demo: starting the MCAP recorder (all topics)")
            recorder = group.start("recorder", stack["recorder"].argv())
            time.sleep(1.0)  # let it discover the planner's latched gait before the walk starts
            if not recorder.running:
                raise RuntimeError(f"the recorder did not start:\n{recorder.log()}")

        if args.foxglove is not None:
            print(f"== demo: serving the run to Foxglove at ws://127.0.0.1:{args.foxglove} "
                  "(layout: docs/foxglove_layout.json)")
            group.start("foxglove_bridge", python_module("hzd_logging.foxglove_bridge", "--port", str(args.foxglove)))

        # The controller first: it waits (zero torque) until the board's state arrives, and the board
        # holds the robot until the first enabled command, so nothing moves before both are up and
        # the recorder has subscribed to the controller's topics.
        robot = demo_settings(args.robot)
        print(f"== demo: starting the controller (1 kHz loop and the {stack['controller'].parameters['hardware']} "
              "driver in its control process)")
        controller = group.start("controller", stack["controller"].argv())
        if not args.no_record and not group.wait_for_log(recorder, "recording /controller/state", timeout=30):
            raise RuntimeError(f"the recorder did not see the controller's topics:\n{recorder.log()}")
        if steering is not None and not args.no_record and not group.wait_for_log(
                recorder, "recording /cmd_vel", timeout=30):
            raise RuntimeError(f"the recorder did not see the demo's cmd_vel:\n{recorder.log()}")
        print(f"== demo: starting the simulated {robot['name']} (MuJoCo, {args.terrain} ground), "
              f"udp 127.0.0.1:{board_port}")
        board = group.start("sim", stack["sim"].argv())

        total = args.steps if steering is None else steering.steps(args.steps)
        profile = "" if steering is None else f" (a speed profile on cmd_vel from footstrike {LEAD_IN_STEPS})"
        print(f"== demo: walking {total} steps{profile}")
        # every child is watched: a walk without its recorder (an incomplete bag) is not a walk
        watched = [board, controller] + ([] if args.no_record else [recorder])
        outcome = walk(node, monitor, group, watched, steps=args.steps, max_time=args.max_walk_time,
                       steering=steering)
        steps, diagnostics = monitor.snapshot()
        if not planner.running:
            print(f"   warning: the planner exited during the walk (code {planner.popen.returncode}, "
                  f"see {planner.log_path})")
    finally:
        walk_ended = time.time()    # the analysis reports the controller's diagnostics before the shutdown
        print("== demo: stopping every process")
        # the controller before the simulator: it must not see the robot go silent (a "stale state"
        # damping at the end of a good walk), and it leaves the drives disabled
        codes = group.stop_all(first=("controller",))
        node.destroy_node()
        rclpy.try_shutdown()

    outcome = check_exits(outcome, codes, recording=not args.no_record)
    summary = {"outcome": outcome, "steps": steps, "exit_codes": codes, "controller": diagnostics}
    if steering is not None:
        summary["speed_profile"] = steering.summary(monitor.history())
    sim_summary_path = out / "sim_summary.json"
    if sim_summary_path.exists():
        summary["sim"] = sim = json.loads(sim_summary_path.read_text())
        walked_time = sim["sim_time"]
        summary["distance"] = sim["q"][0] - start_x
        summary["mean_speed"] = summary["distance"] / walked_time if walked_time > 0 else 0.0
        # the exoskeleton's time phase keeps switching legs after a fall: the simulator's COM tells
        # (its pose when the controller last drove it: after the stop the unpowered robot sags, not falls)
        driven = sim.get("driven_pose") or sim
        by_com = demo_settings(args.robot)["fall_by_com_height"]
        if outcome == "walked" and by_com and driven.get("com_height", math.inf) < FALL_COM_HEIGHT:
            outcome = summary["outcome"] = f"fell: COM {driven['com_height']:.2f} m, below {FALL_COM_HEIGHT} m"
    if not args.no_record:
        summary["analysis"] = analyse(out, walk_end=walk_ended, notes=run_notes(summary))
    (out / "demo_summary.json").write_text(json.dumps(summary, indent=2, default=str))
    print_summary(summary, out)
    return 0 if outcome == "walked" else 1


STOPPED_CLEANLY = (0, -2, 130)      # exit codes of a process that stopped on our SIGINT


def check_exits(outcome: str, codes: dict[str, int], *, recording: bool) -> str:
    """A walk is only "walked" when the processes it needs stopped cleanly: the recorder's exit
    finalises the bag, the controller's leaves the drives disabled."""
    if outcome != "walked":
        return outcome
    needed = ["controller", "sim"] + (["recorder"] if recording else [])
    failed = [f"{name} exited with code {codes[name]}" for name in needed
              if name in codes and codes[name] not in STOPPED_CLEANLY]
    return outcome if not failed else "walked, but " + "; ".join(failed) + " (the bag may be incomplete)"


def run_notes(summary: dict) -> list[str]:
    """The demo's own results, for the top of the analysis report."""
    notes = [f"outcome={summary['outcome']}", f"steps counted by the demo={summary['steps']}"]
    if "mean_speed" in summary:
        notes.append(f"distance={summary['distance']:.2f} m in {summary['sim']['sim_time']:.2f} s simulated, "
                     f"mean speed {summary['mean_speed']:.3f} m/s")
    return notes


def analyse(out: Path, *, walk_end: float, notes: list[str]) -> dict:
    from hzd_logging.analysis import main as analysis_main

    print("== demo: analysing the bag")
    note_args = [item for note in notes for item in ("--note", note)]
    try:
        analysis_main([str(out / "bag"), "-o", str(out / "analysis"), "--walk-end", f"{walk_end:.6f}", *note_args])
    except SystemExit:
        pass
    summary_file = out / "analysis" / "summary.json"
    return json.loads(summary_file.read_text()) if summary_file.exists() else {}


def print_summary(summary: dict, out: Path) -> None:
    controller = summary.get("controller", {})
    sim = summary.get("sim", {})
    counters = sim.get("counters", {})
    dropped = sum(value for key, value in counters.items() if key.startswith("dropped"))
    print()
    print(f"outcome: {summary['outcome']}")
    print(f"steps: {summary['steps']}")
    if controller:       # its last diagnostics before the shutdown, not the shutdown's
        reason = f" ({controller['reason']})" if controller.get("reason") else ""
        print(f"controller at the end of the walk: mode {controller.get('mode', '?')}{reason}")
    if "mean_speed" in summary:
        print(f"distance {summary['distance']:.2f} m in {sim['sim_time']:.2f} s simulated: "
              f"mean speed {summary['mean_speed']:.3f} m/s")
    print(f"loop period p50/p99/max: {controller.get('period_p50_ms', '?')} / {controller.get('period_p99_ms', '?')} / "
          f"{controller.get('period_max_ms', '?')} ms; overruns {controller.get('overruns', '?')}")
    print(f"controller compute p50/p99: {controller.get('compute_p50_us', '?')} / "
          f"{controller.get('compute_p99_us', '?')} us ({controller.get('tick', '?')} tick)")
    driver = {key.removeprefix("driver."): value for key, value in controller.items()
              if key.startswith("driver.") and (key.startswith("driver.dropped") or key.endswith("timeouts"))}
    print(f"dropped packets at the board: {dropped}; at the driver: {driver}")
    print(f"gait: {out / 'gait.yaml'}")
    print_speed_profile(summary.get("speed_profile"))
    report = out / "analysis" / "report.html"
    plots = f"   plots: {out / 'analysis'}" if (out / "analysis").is_dir() else ""
    print(f"log: {out / 'bag'}{plots}   process logs: {out / 'logs'}")
    if report.is_file():
        print(f"report: {report}")


def print_speed_profile(profile: dict | None) -> None:
    """Per commanded speed: where its gait took over and the speed of its last steps (the controller's own
    per-step speeds; the analysis measures them again from the bag)."""
    if profile is None:
        return
    if profile["cmd_vel"] != "followed":
        print(f"speed profile: not walked, {profile['cmd_vel']}")
        return
    print("speed profile (by the controller's diagnostics; the analysis measures the bag's state):")
    for row in profile["segments"]:
        print(f"  {speed_steps.describe(row)}")


if __name__ == "__main__":
    sys.exit(main())
