#!/usr/bin/env python3
"""Benchmark: walking AMBER-3M on speed commands (cmd_vel), from the shipped speed library.

Part 1, in this process: the time to load the library (each entry polished by IPOPT and checked), and the
time to produce the gait for a commanded speed -- the blend of the two entries around it and every check
controller_node runs on it before handing it to the control process (GaitTracker, model digest, the
figures that apply) -- at ``--blends`` random speeds (``--seed``).

Part 2, through the ROS graph: controller_node and amber_driver's sim_board (MuJoCo) walk while this
script publishes a profile of forward speeds (``--profile``), each ``--steps`` steps after the previous
command's gait reached the commanded speed, at a random phase of the step. Per command: the step count it
arrived in and the footstrike at which the first gait towards it took over (the controller's own
/diagnostics), the time from the publish to that footstrike (the step_count message), and the measured mean
hip speed of every step after it (the controller's ``speed_step_history``) against the command.

Part 3, with the planner node running beside them: speeds between the library's entries (``--exact``); the
controller walks the blend at once and asks the planner for the exact gait, which becomes a library entry:
the time from the goal to its adoption, and the footstrike it was first walked at.

    source ros2_ws/env.sh && python benchmarks/bench_speed_commands.py [--profile 0.45 0.6 0.45] [--json PATH]
"""

from __future__ import annotations

import argparse
import json
import os
import random
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from machine import describe_machine

REPO = Path(__file__).resolve().parent.parent
GAIT = REPO / "docs" / "results" / "gaits" / "amber3m_w1_1_w2_1.yaml"
STATUS = "/controller: control loop"


def library_figures(blends: int, seed: int) -> dict:
    from hzd_core.control import GaitTracker
    from hzd_core.control.config import controller_model
    from hzd_core.gait_blend import SpeedGaits
    from hzd_core.gait_model_check import check_on_model
    from hzd_core.trajopt import speed_library

    start = time.perf_counter()
    table = SpeedGaits.from_gaits(speed_library.load_speed_gaits("amber3m"))
    load = time.perf_counter() - start
    _, model_file = controller_model(table.gaits[0], None)
    rng = random.Random(seed)
    blend_times, total_times = [], []
    for _ in range(blends):
        speed = rng.uniform(table.low, table.high)
        start = time.perf_counter()
        gait = table.gait_for(speed)
        blended = time.perf_counter()
        GaitTracker.from_gait(gait)
        controller_model(gait, model_file)
        check_on_model(gait, model_file)
        done = time.perf_counter()
        blend_times.append(blended - start)
        total_times.append(done - start)
    return {"speeds": list(table.speeds), "load_s": load, "blend_ms": _spread(blend_times, 1e3),
            "blend_and_checks_ms": _spread(total_times, 1e3)}


def _spread(values, scale) -> dict:
    ordered = sorted(v * scale for v in values)
    return {"median": statistics.median(ordered), "p99": ordered[int(0.99 * (len(ordered) - 1))],
            "max": ordered[-1], "count": len(ordered)}


def start_planner(folder: Path, log):
    """planner_node (its NLP cache in ``folder``), for the exact solves that replace blends."""
    return subprocess.Popen([sys.executable, "-m", "hzd_planner.node", "--ros-args", "-p",
                             f"cache_dir:={folder / 'cache'}"], stdout=log, stderr=subprocess.STDOUT)


def walk(profile, steps_each: int, seed: int, folder: Path, exact_speeds=()) -> dict:
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import Twist
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from std_msgs.msg import UInt32

    from hzd_core.udp import free_udp_port

    board_port, driver_port = free_udp_port(), free_udp_port()
    python = [sys.executable, "-m"]
    logs = {name: open(folder / f"{name}.log", "w") for name in ("controller", "sim_board", "planner")}  # noqa: SIM115
    planner = start_planner(folder, logs["planner"]) if exact_speeds else None
    controller = subprocess.Popen(python + [
        "hzd_controller.node", "--ros-args", "-p", f"gait_file:={GAIT}", "-p", f"board_port:={board_port}",
        "-p", f"local_port:={driver_port}", "-p", "stale_timeout:=0.1", "-p", "diagnostics_rate:=20.0"],
        stdout=logs["controller"], stderr=subprocess.STDOUT)
    board = subprocess.Popen(python + [
        "amber_driver.sim_board", "--board-port", str(board_port), "--driver-port", str(driver_port),
        "--initial-gait", str(GAIT)], stdout=logs["sim_board"], stderr=subprocess.STDOUT)
    rclpy.init()
    node = rclpy.create_node("bench_speed_commands")
    latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    seen = {"steps": 0, "strikes": {}, "values": {}, "history": {}}

    def on_steps(message):
        seen["steps"] = message.data
        seen["strikes"].setdefault(message.data, time.monotonic())

    def on_diagnostics(message):
        for status in message.status:
            if status.name == STATUS:
                values = {item.key: item.value for item in status.values}
                seen["values"] = values
                for step, speed in json.loads(values.get("speed_step_history") or "[]"):
                    seen["history"][int(step)] = float(speed)
                step = values.get("speed_gait_step")
                if step:
                    seen.setdefault("take_overs", {}).setdefault(int(step), float(values["speed_gait"]))

    node.create_subscription(UInt32, "/controller/step_count", on_steps, latched)
    node.create_subscription(DiagnosticArray, "/diagnostics", on_diagnostics, 10)
    publisher = node.create_publisher(Twist, "/cmd_vel", 10)

    def spin_until(predicate, timeout=120.0):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline and not predicate():
            if controller.poll() is not None or board.poll() is not None or seen["values"].get("mode") == "damping":
                raise RuntimeError(f"the walk stopped: {seen['values'].get('reason')} (logs in {folder})")
            rclpy.spin_once(node, timeout_sec=0.01)
        if not predicate():
            raise RuntimeError(f"timed out (logs in {folder})")

    rng = random.Random(seed)
    commands, exact = [], []
    try:
        spin_until(lambda: seen["steps"] >= 4 and "speed_library" in seen["values"])
        for speed in profile:
            strike = seen["strikes"].get(seen["steps"], time.monotonic())
            time.sleep(max(strike + rng.uniform(0.0, 0.35) - time.monotonic(), 0.0))     # a random phase
            message = Twist()
            message.linear.x = float(speed)
            sent = time.monotonic()
            publisher.publish(message)
            spin_until(lambda speed=speed: seen["values"].get("speed_gait") == f"{speed:.4f}")
            command_step = int(seen["values"]["speed_command_step"])
            reached = int(seen["values"]["speed_gait_step"])
            spin_until(lambda reached=reached: seen["steps"] >= reached + steps_each)
            first = min(step for step in seen["take_overs"] if step > command_step)
            commands.append({"speed": speed, "command_step": command_step, "first_take_over_step": first,
                             "reached_step": reached, "publish_to_take_over_s": seen["strikes"][first] - sent,
                             "step_speeds": {step: seen["history"][step] for step in sorted(seen["history"])
                                             if command_step < step <= reached + steps_each}})
        for speed in exact_speeds:
            exact.append(_exact_solve(node, publisher, seen, spin_until, speed))
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
        for process in (controller, board, planner):
            if process is None:
                continue
            process.terminate()
            process.wait(10)
    return {"commands": commands, "exact": exact, "blend_errors": seen["values"].get("speed_blend_errors")}


def _exact_solve(node, publisher, seen, spin_until, speed: float) -> dict:
    """Command a speed between library entries; the controller asks the planner for its exact gait: the
    time from the command to the gait adopted as an entry (the controller's figure, from its goal's send,
    which follows the command at once) and the footstrike it was first walked at."""
    from geometry_msgs.msg import Twist
    adopted = int(seen["values"].get("speed_exact_adopted") or 0)
    message = Twist()
    message.linear.x = float(speed)
    sent = time.monotonic()
    publisher.publish(message)
    spin_until(lambda: int(seen["values"].get("speed_exact_adopted") or 0) > adopted or
               int(seen["values"].get("speed_exact_failed") or 0) + int(seen["values"].get("speed_exact_refused")
                                                                        or 0) > 0, timeout=120.0)
    values = dict(seen["values"])
    arrived = time.monotonic() - sent
    spin_until(lambda: seen["values"].get("speed_gait_source") == "entry" and
               seen["values"].get("speed_gait_walked") == f"{speed:.4f}", timeout=60.0)
    return {"speed": speed, "adopted": int(values.get("speed_exact_adopted") or 0) > adopted,
            "controller_s": float(values.get("speed_exact_last_s") or "nan"), "seen_by_probe_s": arrived,
            "walked_at_step": int(seen["values"]["speed_gait_step"]), "error": values.get("speed_exact_last_error")}


def report(figures: dict, walked: dict) -> None:
    print(f"speed library: {len(figures['speeds'])} gaits, {figures['speeds'][0]:g}-{figures['speeds'][-1]:g} m/s; "
          f"loaded and polished in {figures['load_s']:.2f} s")
    for key in ("blend_ms", "blend_and_checks_ms"):
        spread = figures[key]
        print(f"{key}: median {spread['median']:.2f}, p99 {spread['p99']:.2f}, max {spread['max']:.2f} "
              f"({spread['count']} speeds)")
    for command in walked["commands"]:
        speed = command["speed"]
        steps = command["step_speeds"]
        line = " ".join(f"{v:.3f}" for v in steps.values())
        within = [step - command["command_step"] for step, v in steps.items() if abs(v - speed) <= 0.05 * speed]
        settled = next((n for n in within if all(abs(steps[s] - speed) <= 0.05 * speed for s in steps
                                                 if s - command["command_step"] >= n)), None)
        first = command["first_take_over_step"] - command["command_step"]
        print(f"{speed:.3f} m/s: arrived in step {command['command_step']}, first gait at footstrike "
              f"{command['first_take_over_step']} ({first} step, "
              f"{command['publish_to_take_over_s']:.3f} s after the publish), commanded gait at "
              f"{command['reached_step']}; within 5 % from step +{settled} after the command "
              f"(+{None if settled is None else settled - first} under the new gaits); per step: {line}")
    for solve in walked["exact"]:
        print(f"exact {solve['speed']:.3f} m/s gait: adopted {solve['adopted']} {solve['controller_s']:.3f} s after "
              f"the goal ({solve['seen_by_probe_s']:.3f} s after the command, as /diagnostics saw it), walked from "
              f"footstrike {solve['walked_at_step']} {solve['error'] or ''}")
    print(f"blend errors: {walked['blend_errors']}")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--profile", type=float, nargs="+", default=[0.45, 0.6, 0.45, 0.8, 0.5])
    parser.add_argument("--steps", type=int, default=10, help="steps walked after each command's gait is in force")
    parser.add_argument("--blends", type=int, default=200)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--exact", type=float, nargs="*", default=[0.57, 0.72],
                        help="speeds between library entries commanded after the profile, with the planner node "
                             "running: the time its exact gait takes to replace the blend (none: no planner)")
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args()
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    print(describe_machine())
    figures = library_figures(args.blends, args.seed)
    with tempfile.TemporaryDirectory(prefix="bench_speed_") as folder:
        walked = walk(args.profile, args.steps, args.seed, Path(folder), args.exact)
    report(figures, walked)
    if args.json:
        args.json.write_text(json.dumps({"library": figures, "walk": walked}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
