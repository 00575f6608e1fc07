"""Benchmark the HZD controller: compute time per tick, and the 1 kHz loop's period.

1. ``HzdController.update`` on states along the synthetic AMBER-3M gait (both stance legs, the
   desired-output filter active part of the time, footstrikes included): p50 / p99 / max per call
   (target < 50 us).
2. ``ControlLoop`` at 1 kHz for ``--seconds`` (default 10) against the in-process SteadyHardware:
   period p50 / p99 / max, compute p50 / p99 / max, overruns and skipped ticks. With ``--drain`` a
   second thread drains the sample deque and builds JointState-sized arrays as the node's publisher
   thread does (no ROS), to show the cost of sharing the GIL.
4. With ``--walk GAIT_FILE``: the controller walks the gait in MuJoCo through the real AMBER UDP
   protocol (sim board and driver in this process, lockstep: no timing effects) for ``--walk-seconds``
   with each ``--gains KP,KD`` pair (default: the controller's defaults); steps, distance, the
   phase at each footstrike and whether it fell back to damping.
3. With ``--node``: controller_node (steady hardware) as its own process for ``--seconds``, publishing
   both JointState topics at 1 kHz; a subscriber counts what arrives, and the node's last
   /diagnostics gives its loop statistics (ROS_DOMAIN_ID 39, localhost only).

Usage: PYTHONPATH=src/hzd_core:src/hzd_controller .venv/bin/python benchmarks/bench_controller.py [--seconds S]
       [--drain] [--node] [--realtime-priority P] [--walk GAIT_FILE [--gains KP,KD ...]] [--json PATH]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import threading
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
for package in ("hzd_core", "hzd_controller", "amber_driver"):
    sys.path.insert(0, str(ROOT / "src" / package))

from machine import describe_machine  # noqa: E402 (benchmarks/machine.py, next to this script)

from hzd_controller.loop import ControlLoop  # noqa: E402
from hzd_controller.steady_hardware import SteadyHardware  # noqa: E402
from hzd_core.amber3m.synthetic import make_synthetic_amber_gait, synthetic_state  # noqa: E402
from hzd_core.control import ControllerConfig, GaitTracker, HzdController  # noqa: E402
from hzd_core.hardware import RobotState  # noqa: E402


def make_controller(gait):
    tracker = GaitTracker.from_gait(gait)
    return HzdController(tracker, ControllerConfig.for_tracker(tracker))


def walking_states(gait, count: int, dt: float = 0.001):
    """States along the gait at the nominal speed; the swing foot lands at phase 0.97 (early)."""
    states, tau, left = [], 0.0, False
    for k in range(count):
        q, dq = synthetic_state(gait, tau, left_stance=left)
        swing_down = tau >= 0.97
        contact = np.array([not left or swing_down, left or swing_down])
        states.append(RobotState(stamp=k * dt, q=q, dq=dq, contact=contact))
        tau += dt / gait.step_duration
        if swing_down:
            tau, left = 0.03, not left
    return states


def bench_compute(gait, count: int) -> dict:
    controller = make_controller(gait)
    states = walking_states(gait, count)
    for state in states[:2000]:                       # warm up (and leave the start-up blend)
        controller.update(state, state.stamp)
    controller = make_controller(gait)
    durations = np.empty(count)
    clock = time.perf_counter_ns
    for i, state in enumerate(states):
        started = clock()
        controller.update(state, state.stamp)
        durations[i] = clock() - started
    durations *= 1e-3
    return {
        "calls": count, "footstrikes": controller.data.steps,
        "compute_p50_us": float(np.percentile(durations, 50)), "compute_p99_us": float(np.percentile(durations, 99)),
        "compute_max_us": float(durations.max()),
    }


def drain(loop: ControlLoop, stop: threading.Event) -> None:
    """What the node's publisher thread does per sample, minus the DDS write."""
    from array import array

    while not stop.wait(0.002):
        while loop.samples:
            info = loop.samples.popleft()
            for values in (info.state.q, info.state.dq, info.position, info.velocity, info.torque):
                array("d").frombytes(np.ascontiguousarray(values, dtype=float).tobytes())


def bench_loop(gait, seconds: float, *, with_drain: bool, priority: int | None = None) -> dict:
    hardware = SteadyHardware.from_gait(gait)
    hardware.configure()
    hardware.activate()
    loop = ControlLoop(hardware, make_controller(gait), period=0.001, stats_window=int(seconds * 1000) + 10,
                       realtime_priority=priority)
    stop = threading.Event()
    drainer = threading.Thread(target=drain, args=(loop, stop), daemon=True) if with_drain else None
    previous_interval = sys.getswitchinterval()
    sys.setswitchinterval(0.0002)                     # as the node does
    cpu_started, started = time.process_time(), time.monotonic()
    try:
        if drainer:
            drainer.start()
        loop.start()
        time.sleep(seconds)
        loop.stop()
    finally:
        stop.set()
        sys.setswitchinterval(previous_interval)
    elapsed = time.monotonic() - started
    cpu = time.process_time() - cpu_started
    stats = loop.stats()
    return {
        "seconds": elapsed, "ticks": stats.ticks, "expected_ticks": int(elapsed / 0.001),
        "overruns": stats.overruns, "skipped": stats.skipped, "drain_thread": with_drain,
        "period_p50_ms": stats.period_p50 * 1e3, "period_p99_ms": stats.period_p99 * 1e3,
        "period_max_ms": stats.period_max * 1e3, "compute_p50_us": stats.compute_p50 * 1e6,
        "compute_p99_us": stats.compute_p99 * 1e6, "compute_max_us": stats.compute_max * 1e6,
        "cpu_percent_of_one_core": 100.0 * cpu / elapsed, "scheduling": loop.priority_note,
    }


def bench_node(gait, seconds: float) -> dict:
    """The node in a process of its own, with a probe subscriber in this one."""
    import subprocess
    import tempfile

    os.environ.update(ROS_DOMAIN_ID="39", ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState

    folder = Path(tempfile.mkdtemp(prefix="bench_controller_"))
    gait_file = gait.save(folder / "gait.yaml")
    environment = dict(os.environ, PYTHONPATH=os.pathsep.join(
        [str(ROOT / "src" / name) for name in ("hzd_core", "hzd_controller")] + [os.environ.get("PYTHONPATH", "")]))
    process = subprocess.Popen([sys.executable, "-m", "hzd_controller.node", "--ros-args", "-p",
                                f"gait_file:={gait_file}", "-p", "hardware:=steady"], env=environment)
    rclpy.init()
    probe = rclpy.create_node("bench_controller_probe")
    counts = {"state": 0, "command": 0}
    diagnostics = []
    qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.BEST_EFFORT)

    def counter(topic):
        def count(_message):
            counts[topic] += 1
        return count

    probe.create_subscription(JointState, "/controller/state", counter("state"), qos)
    probe.create_subscription(JointState, "/controller/command", counter("command"), qos)
    probe.create_subscription(DiagnosticArray, "/diagnostics", diagnostics.append, 10)
    try:
        deadline = time.monotonic() + 30.0
        while not diagnostics and time.monotonic() < deadline:     # started and discovered
            rclpy.spin_once(probe, timeout_sec=0.1)
        counts.update(state=0, command=0)
        started = time.monotonic()
        while time.monotonic() - started < seconds:
            rclpy.spin_once(probe, timeout_sec=0.05)
        elapsed = time.monotonic() - started
    finally:
        process.send_signal(2)
        process.wait(15)
        probe.destroy_node()
        rclpy.try_shutdown()
    values = {item.key: item.value for item in diagnostics[-1].status[0].values} if diagnostics else {}
    return {"seconds": elapsed, "state_messages_received": counts["state"],
            "command_messages_received": counts["command"], "node_diagnostics": values}


def walk_gait(gait_file: Path, seconds: float, kp: float, kd: float) -> dict:
    """Lockstep closed loop: board tick (state out, newest command in, 1 ms of physics), controller tick."""
    import dataclasses
    import select
    import socket

    from amber_driver.sim_board import SimBoard, initial_state
    from hzd_controller.hardware_factory import make_hardware
    from hzd_core.gait import Gait
    from hzd_core.planar.mujoco import PlanarMujocoSim

    gait = Gait.load(gait_file)
    sim = PlanarMujocoSim()
    sim.reset(*initial_state(sim, gait_file))
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        probe.bind(("127.0.0.1", 0))
        driver_port = probe.getsockname()[1]
    board = SimBoard(sim, board_port=0, driver_port=driver_port).open()
    hardware = make_hardware("amber_udp", gait, board_host="127.0.0.1", board_port=board.endpoint.local_address[1],
                             local_port=driver_port)
    tracker = GaitTracker.from_gait(gait)
    controller = HzdController(tracker, ControllerConfig.for_tracker(tracker, kp=kp, kd=kd))
    impact_phases, outcome = [], "walking"
    try:
        hardware.configure()
        hardware.activate()
        for k in range(int(seconds / 0.001)):
            board.tick()
            select.select([hardware.fileno()], [], [], 0.5)
            now = k * 0.001                                   # the simulation's clock: lockstep
            state = dataclasses.replace(hardware.read(), stamp=now)
            torque, info = controller.update(state, now)
            hardware.write(torque)
            if info.impact:
                impact_phases.append(controller.data.last_impact_phase)
            if info.mode.value != "walking":
                outcome = f"{info.mode.value} at {now:.3f} s: {info.reason}"
                break
    finally:
        hardware.close()
        board.close()
    q = sim.state()[0]
    return {"gait": str(gait_file), "kp": kp, "kd": kd, "seconds": seconds, "outcome": outcome,
            "steps": controller.data.steps, "distance_m": float(q[0] - gait.post_impact_q[0]),
            "hip_height_m": float(q[1]), "pitch": float(q[2]),
            "impact_phase_mean": float(np.mean(impact_phases)) if impact_phases else float("nan"),
            "impact_phase_min": float(np.min(impact_phases)) if impact_phases else float("nan")}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=10.0, help="loop run length")
    parser.add_argument("--calls", type=int, default=20000, help="update calls for the compute benchmark")
    parser.add_argument("--drain", action="store_true", help="also drain samples from a second thread")
    parser.add_argument("--node", action="store_true", help="also run controller_node and count its messages")
    parser.add_argument("--realtime-priority", type=int, default=None,
                        help="run the loop thread SCHED_FIFO at this priority (needs CAP_SYS_NICE)")
    parser.add_argument("--walk", type=Path, help="walk this gait file in MuJoCo (lockstep) and report")
    parser.add_argument("--walk-seconds", type=float, default=6.0)
    parser.add_argument("--gains", nargs="*", default=[], help="KP,KD pairs for --walk (default: the defaults)")
    parser.add_argument("--json", type=Path, help="write the results here too")
    arguments = parser.parse_args()

    gait = make_synthetic_amber_gait()
    results = {"machine": describe_machine(), "compute": bench_compute(gait, arguments.calls)}
    compute = results["compute"]
    print(f"machine: {results['machine']}")
    print(f"update(): {compute['calls']} calls, {compute['footstrikes']} footstrikes: p50 "
          f"{compute['compute_p50_us']:.1f} us, p99 {compute['compute_p99_us']:.1f} us, max "
          f"{compute['compute_max_us']:.1f} us (target < 50 us)")
    for with_drain in ([False, True] if arguments.drain else [False]):
        loop = bench_loop(gait, arguments.seconds, with_drain=with_drain, priority=arguments.realtime_priority)
        results["loop_with_drain" if with_drain else "loop"] = loop
        print(f"loop{' + drain thread' if with_drain else ''}: {loop['ticks']} ticks of {loop['expected_ticks']} in "
              f"{loop['seconds']:.1f} s, overruns {loop['overruns']}, skipped {loop['skipped']}; period p50 "
              f"{loop['period_p50_ms']:.4f} ms, p99 {loop['period_p99_ms']:.4f} ms, max {loop['period_max_ms']:.3f} "
              f"ms; compute p50 {loop['compute_p50_us']:.1f} us, p99 {loop['compute_p99_us']:.1f} us, max "
              f"{loop['compute_max_us']:.0f} us; CPU {loop['cpu_percent_of_one_core']:.0f} % of a core; "
              f"{loop['scheduling']}")
    if arguments.node:
        node = bench_node(gait, arguments.seconds)
        results["node"] = node
        d = node["node_diagnostics"]
        print(f"node: received {node['state_messages_received']} state and {node['command_messages_received']} "
              f"command messages in {node['seconds']:.1f} s; node loop: ticks {d.get('ticks')}, overruns "
              f"{d.get('overruns')}, skipped {d.get('skipped_ticks')}, period p50 {d.get('period_p50_ms')} ms, "
              f"p99 {d.get('period_p99_ms')} ms, max {d.get('period_max_ms')} ms, compute p50 "
              f"{d.get('compute_p50_us')} us, p99 {d.get('compute_p99_us')} us; published "
              f"{d.get('samples_published')}, dropped {d.get('samples_dropped')}")
    if arguments.walk:
        from hzd_core.control import DEFAULT_KD, DEFAULT_KP

        pairs = [tuple(float(v) for v in pair.split(",")) for pair in arguments.gains] or [(DEFAULT_KP, DEFAULT_KD)]
        results["walk"] = []
        for kp, kd in pairs:
            walk = walk_gait(arguments.walk, arguments.walk_seconds, kp, kd)
            results["walk"].append(walk)
            print(f"walk {arguments.walk.name} kp={kp:g} kd={kd:g}: {walk['outcome']}; {walk['steps']} steps, "
                  f"{walk['distance_m']:.2f} m in {arguments.walk_seconds:g} s, hip {walk['hip_height_m']:.3f} m, "
                  f"pitch {walk['pitch']:.3f}, footstrike phase mean {walk['impact_phase_mean']:.3f} "
                  f"min {walk['impact_phase_min']:.3f}")
    if arguments.json:
        arguments.json.write_text(json.dumps(results, indent=2))


if __name__ == "__main__":
    main()
