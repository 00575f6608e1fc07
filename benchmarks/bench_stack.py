"""Benchmark of the whole stack running, side by side with the machine's limit.

Runs ``hzd_bringup.demo`` (planner, recorder, simulated board, controller as separate processes,
SCHED_FIFO for the 1 kHz loops where allowed) and, for the same time, ``reference_loop.c``: a C loop of
the same sleep-then-spin pattern with an empty tick, at the same SCHED_FIFO priority, which is what this
machine can do under the stack's load. Reports, from the demo's summary and the C loop:

* loop period p50 / p99 / max and overruns: the controller's and the C loop's;
* the controller's compute per tick (read, update, write) p50 / p99;
* the end-to-end latency from a STATE packet leaving the simulated board to the COMMAND computed
  from it arriving back at the board (measured by the board, same clock): p50 / p99 / max;
* stale-state trips (the demo runs with the controller's default 5 ms limit unless told otherwise);
* messages the recorder kept of those the controller published.

    source ros2_ws/env.sh && python benchmarks/bench_stack.py [--steps 60] [--stale-timeout 0.005]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

from machine import describe_machine

from hzd_core.sim.served import board_priority

HERE = Path(__file__).resolve().parent


def build_reference(folder: Path, name: str, *libraries: str) -> Path:
    binary = folder / name
    subprocess.run(["gcc", "-O2", "-o", str(binary), str(HERE / f"{name}.c"), *libraries, "-lm"], check=True)
    return binary


def realtime_cpu() -> int:
    """The CPU the demo puts its controller on (hzd_bringup.demo's default)."""
    from hzd_bringup.demo import default_realtime_cpu

    return default_realtime_cpu()


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=60)
    parser.add_argument("--stale-timeout", type=float, default=0.005)
    parser.add_argument("--realtime-priority", type=int, default=50)
    parser.add_argument("--busy-wait", type=float, default=1e-4,
                        help="s the C loop spins before each deadline (the controller's busy_wait default)")
    parser.add_argument("--controller-param", action="append", default=[], metavar="NAME:=VALUE",
                        help="passed to the demo's controller (e.g. busy_wait:=0.0001; repeatable)")
    parser.add_argument("--no-reference", action="store_true", help="do not run the C loop beside the demo")
    parser.add_argument("--reference-tick", action="store_true",
                        help="also run reference_tick.c (the controller's tick in C, on loopback UDP) on the "
                             "controller's CPU, one priority below it: what a compiled tick would cost in this stack")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as folder:
        out = Path(folder) / "demo"
        reference = compiled_tick = None
        if not args.no_reference:
            binary = build_reference(Path(folder), "reference_loop")
            command = [str(binary), "3600", str(args.realtime_priority), str(args.busy_wait)]
            reference = subprocess.Popen(command, stdout=subprocess.PIPE, text=True)
        if args.reference_tick:
            binary = build_reference(Path(folder), "reference_tick", "-lz")
            cpu = realtime_cpu()
            # one priority below the controller (the board's): it must not delay the loop under test
            command = [str(binary), "3600", str(board_priority(args.realtime_priority)), str(args.busy_wait)]
            compiled_tick = subprocess.Popen(command, stdout=subprocess.PIPE, text=True, preexec_fn=(
                (lambda: os.sched_setaffinity(0, {cpu})) if cpu >= 0 else None))
        try:
            result = subprocess.run([sys.executable, "-m", "hzd_bringup.demo", "--steps", str(args.steps),
                                     "--out", str(out), "--stale-timeout", str(args.stale_timeout),
                                     "--max-walk-time", str(max(60.0, 1.5 * args.steps)),
                                     "--realtime-priority", str(args.realtime_priority),
                                     *[item for setting in args.controller_param
                                       for item in ("--controller-param", setting)]],
                                    capture_output=True, text=True)
        finally:
            c_loop = stop_reference(reference)
            c_tick = stop_reference(compiled_tick)
        if not (out / "demo_summary.json").exists():
            print(result.stdout[-3000:], result.stderr[-3000:])
            return 1
        summary = json.loads((out / "demo_summary.json").read_text())
    report(summary, c_loop)
    if c_tick:
        figures = " / ".join(f"{c_tick[f'compute_{q}_us']:.1f}" for q in ("p50", "p99", "max"))
        print(f"compiled tick beside the controller (reference_tick.c, its CPU, the board's priority): compute "
              f"p50/p99/max [us] {figures}; {c_tick['failed_ticks']} of {c_tick['ticks']} ticks failed "
              f"({c_tick['scheduling']})")
    return 0 if summary["outcome"] == "walked" else 1


def stop_reference(process) -> dict:
    if process is None:
        return {}
    process.terminate()
    output, _ = process.communicate(timeout=10)
    return json.loads(output.strip().splitlines()[-1])


def report(summary: dict, c_loop: dict) -> None:
    controller, sim, analysis = summary["controller"], summary.get("sim", {}), summary.get("analysis", {})
    print(f"machine: {describe_machine()}")
    print(f"outcome {summary['outcome']}, {summary['steps']} steps, "
          f"{summary.get('mean_speed', float('nan')):.3f} m/s; final reason: {controller.get('reason') or '-'}")
    print(f"controller loop period p50/p99/max [ms]: {controller.get('period_p50_ms')} / "
          f"{controller.get('period_p99_ms')} / {controller.get('period_max_ms')}; overruns "
          f"{controller.get('overruns')} of {controller.get('ticks')} ticks")
    if c_loop:
        print(f"reference C loop beside it [ms]:     {c_loop['period_p50_ms']:.4f} / {c_loop['period_p99_ms']:.4f} / "
              f"{c_loop['period_max_ms']:.4f}; overruns {c_loop['overruns']} of {c_loop['ticks']} ticks "
              f"({c_loop['scheduling']})")
    print(f"controller phase: {controller.get('phase_shifts')} shifts, a packet arrives "
          f"{controller.get('median_lead_us')} us before the tick that reads it (median, last window)")
    print(f"controller ticks that waited for a late state: {controller.get('state_waits')} "
          f"({controller.get('state_waits_answered')} answered in time)")
    print(f"controller compute per tick ({controller.get('tick')} tick) p50/p99 [us]: "
          f"{controller.get('compute_p50_us')} / "
          f"{controller.get('compute_p99_us')}; a tick starts after its deadline by p50/p99 [us] "
          f"{controller.get('late_p50_us')} / {controller.get('late_p99_us')}")
    print("controller tick phases p50/p99 [us]: " + ", ".join(
        f"{phase} {controller.get(f'{phase}_p50_us')} / {controller.get(f'{phase}_p99_us')}"
        for phase in ("read", "update", "write", "sink")))
    if "longest_state_silence_ms" in sim:
        print(f"board: longest gap between two STATE packets {sim['longest_state_silence_ms']:.2f} ms, "
              f"{sim['state_silences_over_5ms']} gaps over 5 ms; board overruns {sim.get('overruns')} "
              f"of {sim.get('ticks')} ticks; its longest tick {sim.get('longest_tick_ms', float('nan')):.2f} ms, "
              f"latest wake-up {sim.get('longest_late_wake_ms', float('nan')):.2f} ms after its deadline")
    print(f"garbage collections (gen 0/1/2) and the longest pause [ms]: controller "
          f"{controller.get('gc_collections')} {controller.get('gc_longest_ms')}; board "
          f"{sim.get('gc_collections')} {sim.get('gc_longest_ms')}")
    round_trip = sim.get("round_trip_us", {})
    if round_trip:
        print(f"board STATE -> COMMAND round trip p50/p99/max [ms]: {round_trip['p50'] / 1e3:.3f} / "
              f"{round_trip['p99'] / 1e3:.3f} / {round_trip['max'] / 1e3:.3f} ({sim['round_trip_samples']} samples)")
    recorded = analysis.get("bag_state_messages")
    published = int(controller.get("samples_published", 0) or 0)
    if recorded and published:
        share = 100 * recorded / published
        print(f"recorder kept {recorded} of {published} /controller/state messages ({share:.1f} %)")


if __name__ == "__main__":
    sys.exit(main())
