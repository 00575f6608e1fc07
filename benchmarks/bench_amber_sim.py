"""Benchmark the simulated AMBER-3M: MuJoCo real-time factor, and the driver round trip over UDP.

1. Real-time factor of the robot alone (no network): simulated seconds per wall second for
   a) bare ``mj_step`` at the default 0.5 ms timestep, b) the sim board's per-tick work
   (state read-out + 1 ms of physics in two steps), on flat and rough ground.
2. Round-trip latency: ``sim_board`` runs as its own process in real time; an echo client on
   ``AmberUdpHardware`` waits for each STATE (select on its socket) and answers at once with a
   zero-torque COMMAND. The board timestamps each STATE as it leaves and the COMMAND that names
   it as it arrives (time.monotonic, same machine): p50 / p99 / max of that round trip.
3. Lockstep (``--no-realtime``) throughput of the same loop: how much faster than real time a
   closed-loop run through the real protocol goes (what robustness sweeps can use).

Usage: PYTHONPATH=src/hzd_core:src/amber_driver .venv/bin/python benchmarks/bench_amber_sim.py [--duration S]
"""

from __future__ import annotations

import argparse
import json
import os
import select
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import mujoco
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
for package in ("hzd_core", "amber_driver"):
    sys.path.insert(0, str(ROOT / "src" / package))

from machine import describe_machine  # noqa: E402 (benchmarks/machine.py, next to this script)

from amber_driver.hardware import AmberUdpHardware  # noqa: E402
from hzd_core.planar.mujoco import PlanarMujocoSim  # noqa: E402


def real_time_factor(terrain: str, *, simulated_seconds: float) -> dict:
    sim = PlanarMujocoSim(terrain=terrain)
    steps = int(simulated_seconds / sim.timestep)
    sim.reset()
    start = time.perf_counter()
    for _ in range(steps):
        mujoco.mj_step(sim.model, sim.data)
    bare = sim.time / (time.perf_counter() - start)

    sim.reset()
    substeps = round(0.001 / sim.timestep)
    ticks = int(simulated_seconds / 0.001)
    start = time.perf_counter()
    for _ in range(ticks):
        sim.state()
        sim.step(np.zeros(4), n=substeps)
    board = sim.time / (time.perf_counter() - start)
    return {"terrain": terrain, "mj_step_rtf": bare, "board_tick_rtf": board}


def round_trip(duration: float, *, realtime: bool = True) -> dict:
    """Run sim_board (its own process) against a zero-torque echo client; the board's summary."""
    hardware = AmberUdpHardware(board_port=_free_port())
    hardware.configure()
    hardware.activate()
    summary_file = Path(tempfile.mkdtemp()) / "summary.json"
    environment = dict(os.environ, PYTHONPATH=os.pathsep.join(
        [str(ROOT / "src" / "hzd_core"), str(ROOT / "src" / "amber_driver"), os.environ.get("PYTHONPATH", "")]))
    board = subprocess.Popen(
        [sys.executable, "-m", "amber_driver.sim_board", "--board-port", str(hardware.board_address[1]),
         "--driver-port", str(hardware.local_address[1]), "--duration", str(duration),
         "--stop-after-silence", "5", "--summary", str(summary_file), "--realtime" if realtime else "--no-realtime"],
        env=environment, stdout=subprocess.PIPE, text=True)
    board.stdout.readline()
    answered, last = 0, None
    start = time.monotonic()
    try:
        while board.poll() is None:
            readable, _, _ = select.select([hardware.fileno()], [], [], 0.1)
            if not readable:
                continue
            state = hardware.read()
            if state is not None and state.sequence != last:
                last = state.sequence
                hardware.write(np.zeros(4))
                answered += 1
    finally:
        hardware.close()
        board.wait(timeout=30)
    wall = time.monotonic() - start
    summary = json.loads(summary_file.read_text())
    return {"answered": answered, "wall_time": wall, **summary}


def _free_port() -> int:
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--duration", type=float, default=5.0, help="seconds of the round-trip run")
    parser.add_argument("--rtf-seconds", type=float, default=5.0, help="simulated seconds per RTF measurement")
    arguments = parser.parse_args()
    print(f"machine: {describe_machine()}")
    for terrain in ("flat", "rough:0.02:1"):
        result = real_time_factor(terrain, simulated_seconds=arguments.rtf_seconds)
        print(f"real-time factor on {terrain:13s}: bare mj_step (0.5 ms) {result['mj_step_rtf']:7.1f} x, "
              f"board tick (state + 1 ms physics) {result['board_tick_rtf']:6.1f} x")
    result = round_trip(arguments.duration)
    rtt = result.get("round_trip_us", {})
    counters = result["counters"]
    print(f"round trip STATE out -> COMMAND back over UDP loopback ({result['round_trip_samples']} of "
          f"{result['ticks']} ticks matched): p50 {rtt.get('p50', float('nan')):.0f} us, "
          f"p99 {rtt.get('p99', float('nan')):.0f} us, max {rtt.get('max', float('nan')):.0f} us")
    print(f"board: {result['overruns']} overrun ticks, commands received {counters['received']}, "
          f"superseded {counters['superseded']}, dropped malformed/checksum/order/foreign "
          f"{counters['dropped_malformed']}/{counters['dropped_checksum']}/{counters['dropped_out_of_order']}/"
          f"{counters['dropped_foreign']}")
    lockstep = round_trip(arguments.duration, realtime=False)
    ticks, wall = lockstep["ticks"], lockstep["wall_time"]
    print(f"lockstep (--no-realtime) closed loop through UDP: {ticks} ticks in {wall:.2f} s = {ticks / wall:.0f} "
          f"ticks/s ({lockstep['sim_time'] / wall:.2f} x real time), "
          f"round trip p50 {lockstep['round_trip_us']['p50']:.0f} us")


if __name__ == "__main__":
    main()
