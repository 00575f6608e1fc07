"""Benchmark the Atalante closed loop: 1 kHz, 12 joints, real driver protocol, simulated exoskeleton.

Two processes, as on the robot: ``sim_exo`` (MuJoCo exoskeleton + human behind the bridge's UDP
protocol, paced at 1 kHz wall clock) in its own process, and in this one ``ControlLoop``
(hzd_controller: own thread, absolute deadlines) running ``HzdController`` on the standing
placeholder gait (time phase, degree 7, a stance relabelling every 0.6 s) against
``AtalanteHardware`` (torque -> current, rate limit, watchdog) over UDP on 127.0.0.1.

Reported: the loop's period p50 / p99 / max, compute p50 / p99 / max, overruns and skipped ticks,
the controller's modes, the simulator's ticks / overruns / round trip (state sent -> command
computed from it received), dropped packets on both sides, the exoskeleton's final COM height.
Also a lockstep run (``--lockstep-seconds``, no wall-clock pacing) that times the pure cost of one
round trip through codec + sockets + MuJoCo step.

Usage: PYTHONPATH=src/hzd_core:src/hzd_controller:src/atalante_driver .venv/bin/python
       benchmarks/bench_atalante_loop.py [--seconds S] [--subject H,M | --random-subject SEED]
       [--realtime-priority P] [--json PATH]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
for package in ("hzd_core", "hzd_controller", "atalante_driver"):
    sys.path.insert(0, str(ROOT / "src" / package))

from machine import describe_machine  # noqa: E402 (benchmarks/machine.py, next to this script)

from atalante_driver.hardware import AtalanteHardware  # noqa: E402
from atalante_driver.lockstep import lockstep_exoskeleton, run_lockstep  # noqa: E402
from atalante_driver.sim_exo import parse_subject  # noqa: E402
from hzd_controller.loop import ControlLoop  # noqa: E402
from hzd_core.atalante.gaits import standing_gait  # noqa: E402
from hzd_core.atalante.model import build_model  # noqa: E402
from hzd_core.control.config import ControllerConfig  # noqa: E402
from hzd_core.control.controller import HzdController  # noqa: E402
from hzd_core.control.tracker import GaitTracker  # noqa: E402
from hzd_core.udp import free_udp_port  # noqa: E402

KP, KD = 3000.0, 60.0




def make_controller(model, gait, *, stale_timeout: float) -> HzdController:
    tracker = GaitTracker.from_gait(gait)
    config = ControllerConfig.for_tracker(
        tracker, kp=KP, kd=KD, kd_damping=20.0, torque_limit=model.actuator_array("torque"),
        foot_order=("right_sole", "left_sole"), stale_timeout=stale_timeout, filter_reference="command")
    return HzdController(tracker, config)


class ModeCounter:
    """Wraps the controller to count ticks per mode without touching the loop."""

    def __init__(self, controller):
        self.controller = controller
        self.modes: dict[str, int] = {}
        self.first_reason = ""
        self.started = time.monotonic()

    def update(self, state, now):
        torque, info = self.controller.update(state, now)
        self.modes[str(info.mode)] = self.modes.get(str(info.mode), 0) + 1
        if info.reason and not self.first_reason:
            self.first_reason = f"{info.reason} (at {now - self.started:.3f} s)"
        return torque, info

    def fault(self, reason):
        self.controller.fault(reason)


def bench_realtime(model, gait, subject_text: str | None, seconds: float, priority: int | None) -> dict:
    folder = Path(tempfile.mkdtemp(prefix="bench_atalante_"))
    gait_file = gait.save(folder / "standing.yaml")
    summary_file = folder / "sim_summary.json"
    driver_port = free_udp_port()
    command = [sys.executable, "-m", "atalante_driver.sim_exo", "--bridge-port", "0", "--driver-port",
               str(driver_port), "--initial-gait", str(gait_file), "--stop-after-silence", "1.0",
               "--hold-until-command", "--summary", str(summary_file)]
    if subject_text:
        command += ["--subject", subject_text]
    environment = dict(os.environ, PYTHONPATH=os.pathsep.join(str(ROOT / "src" / p) for p in
                                                              ("hzd_core", "atalante_driver")))
    sim = subprocess.Popen(command, stdout=subprocess.PIPE, text=True, env=environment)
    try:
        banner = sim.stdout.readline().strip()          # "sim_exo listening on HOST:PORT"
        bridge_port = int(banner.rsplit(":", 1)[1])
        hardware = AtalanteHardware(bridge_port=bridge_port, local_port=driver_port, model=model)
        hardware.configure()
        hardware.activate()
        controller = ModeCounter(make_controller(model, gait, stale_timeout=0.02))
        loop = ControlLoop(hardware, controller, period=0.001, stats_window=int(seconds * 1000) + 10,
                           realtime_priority=priority)
        previous_interval = sys.getswitchinterval()
        sys.setswitchinterval(0.0002)
        started, cpu_started = time.monotonic(), time.process_time()
        loop.start()
        time.sleep(seconds)
        loop.stop()
        elapsed, cpu = time.monotonic() - started, time.process_time() - cpu_started
        sys.setswitchinterval(previous_interval)
        stats = loop.stats()
        final_state = hardware.read()
        hardware.close()                                 # sends the disabling zero command: the exo then sags
        sim.wait(timeout=20)
    finally:
        if sim.poll() is None:
            sim.terminate()
            sim.wait(timeout=10)
    sim_summary = json.loads(summary_file.read_text())
    return {
        "seconds": elapsed, "ticks": stats.ticks, "overruns": stats.overruns, "skipped": stats.skipped,
        "period_p50_ms": stats.period_p50 * 1e3, "period_p99_ms": stats.period_p99 * 1e3,
        "period_max_ms": stats.period_max * 1e3, "compute_p50_us": stats.compute_p50 * 1e6,
        "compute_p99_us": stats.compute_p99 * 1e6, "compute_max_us": stats.compute_max * 1e6,
        "loop_cpu_percent_of_one_core": 100.0 * cpu / elapsed, "scheduling": loop.priority_note,
        "controller_modes": controller.modes, "controller_first_reason": controller.first_reason,
        "controller_steps": controller.controller.data.steps,
        "driver": hardware.diagnostics(),
        "pelvis_height_at_stop": float(final_state.q[2]) if final_state is not None else None,
        "standing_pelvis_height": float(gait.post_impact_q[2]),
        "sim": {key: sim_summary[key] for key in ("ticks", "held_ticks", "overruns", "commands_applied",
                                                  "watchdog_trips", "counters")},
        "round_trip_us": sim_summary.get("round_trip_us"),
    }


def bench_lockstep(model, gait, seconds: float) -> dict:
    """Controller answers every state at once; the sim waits for it: the cost of one tick end to end."""
    controller = make_controller(model, gait, stale_timeout=1.0)
    with lockstep_exoskeleton(model, gait.post_impact_q) as (sim, exo, hardware):
        started = time.monotonic()
        run_lockstep(controller, exo, hardware, duration=seconds)
        elapsed = time.monotonic() - started
    latencies = np.asarray(exo.latencies) * 1e6
    return {"simulated_seconds": seconds, "wall_seconds": elapsed, "ticks": exo.ticks,
            "wall_per_tick_us": 1e6 * elapsed / max(exo.ticks, 1),
            "round_trip_p50_us": float(np.percentile(latencies, 50)),
            "round_trip_p99_us": float(np.percentile(latencies, 99)),
            "com_height": float(sim.center_of_mass()[2]), "steps": controller.data.steps}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seconds", type=float, default=10.0, help="realtime closed-loop run length")
    parser.add_argument("--lockstep-seconds", type=float, default=2.0, help="simulated seconds of the lockstep run")
    parser.add_argument("--subject", help="human inside: HEIGHT,MASS[,THIGH,SHANK]; default: empty exoskeleton")
    parser.add_argument("--random-subject", type=int, metavar="SEED")
    parser.add_argument("--realtime-priority", type=int, help="SCHED_FIFO priority for the loop thread")
    parser.add_argument("--json", type=Path, help="also write the results here")
    arguments = parser.parse_args(argv)
    subject = parse_subject(arguments.subject, arguments.random_subject)
    subject_text = None if subject is None else (
        f"{subject.height},{subject.mass},{subject.thigh_length},{subject.shank_length}")
    model = build_model(subject)
    gait = standing_gait(model, step_duration=0.6)
    results = {"machine": describe_machine(), "subject": None if subject is None else subject.__dict__,
               "lockstep": bench_lockstep(model, gait, arguments.lockstep_seconds),
               "realtime_1khz": bench_realtime(model, gait, subject_text, arguments.seconds,
                                               arguments.realtime_priority)}
    realtime = results["realtime_1khz"]
    print(f"machine: {results['machine']}")
    print(f"lockstep: {results['lockstep']['ticks']} ticks, {results['lockstep']['wall_per_tick_us']:.0f} us/tick, "
          f"round trip p50 {results['lockstep']['round_trip_p50_us']:.0f} us p99 "
          f"{results['lockstep']['round_trip_p99_us']:.0f} us")
    print(f"1 kHz closed loop, 12 joints, {realtime['seconds']:.1f} s: period p50 {realtime['period_p50_ms']:.3f} ms "
          f"p99 {realtime['period_p99_ms']:.3f} ms max {realtime['period_max_ms']:.2f} ms; compute p50 "
          f"{realtime['compute_p50_us']:.0f} us p99 {realtime['compute_p99_us']:.0f} us; overruns "
          f"{realtime['overruns']} skipped {realtime['skipped']} of {realtime['ticks']} ticks")
    round_trip = realtime["round_trip_us"] or {}
    print(f"  sim: {realtime['sim']['ticks']} ticks, {realtime['sim']['overruns']} overruns; state -> command round "
          f"trip p50 {round_trip.get('p50', float('nan')):.0f} us p99 {round_trip.get('p99', float('nan')):.0f} us; "
          f"pelvis at {realtime['pelvis_height_at_stop']:.3f} m (standing {realtime['standing_pelvis_height']:.3f} m); "
          f"controller modes {realtime['controller_modes']}, {realtime['controller_steps']} stance switches")
    print(json.dumps(results, indent=1, default=str))
    if arguments.json is not None:
        arguments.json.write_text(json.dumps(results, indent=1, default=str))
    return 0


if __name__ == "__main__":
    sys.exit(main())
