#!/usr/bin/env python3
"""Benchmark: a flood of plan_gait goals, and how long the slowest answer took.

The planner node is started as a process in a ROS domain of its own (localhost discovery, an empty gait
cache, the default ``max_queued_solves`` 4 unless ``--max-queued`` says otherwise); then ``--clients``
client processes (5) send ``--goals`` distinct AMBER goals (100 in all) in one burst, released together;
each cancels every other goal it got accepted the moment it is accepted, and makes a service call (an
invalid request) after every fifth goal (:mod:`hzd_planner.flood`). Reported: how many goals were accepted,
rejected, solved and cancelled, none unanswered; the slowest and median time from sending a goal to its
accept or reject, from a cancel to its response, from a cancel to the goal's CANCELED result, and of a
service call. The planner must answer every goal within 1 s however many there are.

    source ros2_ws/env.sh && python benchmarks/bench_planner_flood.py [--repeat 3] [--clients 5] [--goals 100]
        [--max-queued 4] [--domain N] [--json PATH]

Wall times on a shared machine vary with the other load; the load is printed before and after.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
from pathlib import Path

from machine import describe_machine  # noqa: E402 (benchmarks/machine.py, next to this script)

ROWS = (("slowest_answer", "goal sent -> accepted or rejected, slowest"),
        ("median_answer", "goal sent -> accepted or rejected, median"),
        ("slowest_cancel", "cancel sent -> its response, slowest"),
        ("slowest_cancel_result", "cancel sent -> the goal's CANCELED result, slowest"),
        ("slowest_service", "service call (invalid request) -> its answer, slowest"))


def run_once(folder: Path, args) -> dict:
    from hzd_bringup.processes import ProcessGroup, python_module

    from hzd_planner.flood import FloodSettings, flood, summary

    command = python_module("hzd_planner.node", "--ros-args", "-p", f"cache_dir:={folder / 'gaits'}",
                            "-p", f"max_queued_solves:={args.max_queued}")
    with ProcessGroup(folder / "logs", ROS_DOMAIN_ID=str(args.domain)) as group:
        planner = group.start("planner", command)
        if not group.wait_for_log(planner, "serving /plan_gait", timeout=120):
            raise RuntimeError(f"the planner did not start:\n{planner.log()}")
        settings = FloodSettings(goals_per_client=max(1, args.goals // args.clients))
        figures = summary(flood(args.clients, settings))
        figures["planner_exit"] = planner.stop()
        figures["planner_traceback"] = "Traceback" in planner.log()
    return figures


def report(runs: list[dict]) -> None:
    for number, figures in enumerate(runs, 1):
        print(f"\nrun {number}: {figures['goals']} goals: {figures['accepted']} accepted ({figures['succeeded']} "
              f"solved, {figures['canceled']} cancelled, {figures['aborted']} aborted), {figures['rejected']} "
              f"rejected; unanswered: {figures['unanswered_goals']} goals, {figures['missing_results']} results, "
              f"{figures['unanswered_services']} of {figures['service_calls']} service calls; planner exit "
              f"{figures['planner_exit']}{' with a traceback' if figures['planner_traceback'] else ''}"
              + (f"; client errors: {figures['errors']}" if figures["errors"] else ""))
        for key, label in ROWS:
            print(f"  {label:<55} {figures[key]:7.3f} s")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=1, help="floods, each against a fresh planner")
    parser.add_argument("--clients", type=int, default=5)
    parser.add_argument("--goals", type=int, default=100, help="goals in all, shared by the clients")
    parser.add_argument("--max-queued", type=int, default=4, help="the planner's max_queued_solves")
    parser.add_argument("--domain", type=int, default=None, help="ROS domain (default: one from the process id)")
    parser.add_argument("--json", type=Path, default=Path(tempfile.gettempdir()) / "bench_planner_flood.json")
    args = parser.parse_args()
    args.domain = args.domain if args.domain is not None else 10 + os.getpid() % 90
    # the client processes join the planner's domain, on this machine only
    os.environ.update(ROS_DOMAIN_ID=str(args.domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    results = {"machine_before": describe_machine(), "settings": vars(args) | {"json": str(args.json)}}
    print(f"machine: {results['machine_before']}")
    runs = []
    for _ in range(max(1, args.repeat)):
        with tempfile.TemporaryDirectory(prefix="bench_planner_flood_") as name:
            runs.append(run_once(Path(name), args))
    results["runs"], results["machine_after"] = runs, describe_machine()
    report(runs)
    print(f"\nmachine after: {results['machine_after']}")
    args.json.write_text(json.dumps(results, indent=1, default=str))
    print(f"results: {args.json}")
    answered = all(not run["unanswered_goals"] and not run["missing_results"] and not run["errors"] for run in runs)
    return 0 if answered else 1


if __name__ == "__main__":
    sys.exit(main())
