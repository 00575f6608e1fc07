#!/usr/bin/env python3
"""Benchmark: how long a user waits for a gait, cold and warm, side by side (the targets of docs/performance.md).

In one run, on this machine (printed first, with its load):

* ``hzd-plan --robot amber3m --w1 1 --w2 1``: the whole process (interpreter, imports, NLP, solve,
  gait file), a fresh process each time: with an empty NLP cache (a machine's first run) and with a
  warm one (every later run); and ``--w1 1 --w2 0.3`` (between two gait library entries: two solves) warm;
* the planner node, started as a process in a ROS domain of its own with localhost discovery and an
  empty gait cache (so that every request is solved): start to "serving /plan_gait"; the first AMBER
  request, sent the moment it serves (with a warm and with an empty NLP cache); then new AMBER gaits
  (weights not asked before) through the warm node, by the plan_gait action (what ``request_gait``
  uses) and by the service, round trip from the client's call to its answer; and one ``request_gait``
  process for a new gait (its own rclpy start and DDS discovery, 1-2 s here, included);
* with ``--atalante``: ``hzd-plan --robot atalante`` for (1, 1e-3), (1e-6, 1e6) and (0, 1e6), each a fresh
  process, for the empty exoskeleton and wearers that are not in the shipped gait library (1.58 m 55 kg,
  1.83 m 95 kg; ``--atalante-subjects``), with the default settings (the solve starts from the library's
  nearest gait); with ``--atalante-cold`` also the same processes with the library off
  (``HZD_ATALANTE_LIBRARY=off``: the cold continuation from the torque-only gait, minutes each) and the
  relative objective difference and largest node-state difference of each pair (the same optimum?).

    source ros2_ws/env.sh && python benchmarks/bench_solver_speed.py [--repeat 3] [--atalante [--atalante-cold]]
        [--no-amber] [--no-planner] [--json PATH]

    # the same figures for another checkout (e.g. the code before a change), side by side:
    PYTHONPATH=OTHER/src/hzd_core:OTHER/src/hzd_planner:$PYTHONPATH python benchmarks/bench_solver_speed.py --modules

Between two planner requests the benchmark waits until the node's processes are idle (its next solver
process has warmed up), as a user's requests seconds apart would find it. Wall times on a shared
machine vary with the other load; the load is printed before and after.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from machine import describe_machine  # noqa: E402 (benchmarks/machine.py, next to this script)

NEW_GAITS_ACTION = [(0.0, 1.0), (1.0, 0.3), (0.5, 1.0), (1.0, 2.0)]    # none asked before in the run
NEW_GAITS_SERVICE = [(2.0, 1.0), (1.0, 0.5)]
REQUEST_GAIT_WEIGHTS = (1.0, 0.7)
ATALANTE_WEIGHTS = [(1.0, 1e-3), (1e-6, 1e6), (0.0, 1e6)]
ATALANTE_SUBJECTS = ["empty", "1.58,55", "1.83,95"]     # the two wearers are not library entries


USE_MODULES = False     # --modules: ``python -m`` instead of the console scripts (another checkout via PYTHONPATH)


def executable(name: str, module: str) -> list[str]:
    """The installed console script (what a user runs), else ``python -m module``."""
    found = None if USE_MODULES else shutil.which(name)
    return [found] if found else [sys.executable, "-m", module]


def environment(nlp_cache: Path, domain: int, **extra) -> dict:
    env = dict(os.environ, HZD_NLP_CACHE_DIR=str(nlp_cache), ROS_DOMAIN_ID=str(domain),
               ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", PYTHONUNBUFFERED="1", **extra)
    return env


# ---------------------------------------------------------------------- hzd-plan processes
def run_hzd_plan(arguments: list[str], nlp_cache: Path, domain: int, folder: Path, timeout: float,
                 **extra_environment) -> dict:
    """One fresh ``hzd-plan`` process: wall time, exit status, and what it reports."""
    output = folder / f"gait_{time.monotonic_ns()}.yaml"
    command = executable("hzd-plan", "hzd_planner.cli") + [*arguments, "-q", "-o", str(output)]
    start = time.perf_counter()
    completed = subprocess.run(command, env=environment(nlp_cache, domain, **extra_environment), capture_output=True,
                               text=True, timeout=timeout)
    wall = time.perf_counter() - start
    result = {"wall": wall, "exit": completed.returncode, "load_after": os.getloadavg()[0]}
    if completed.returncode == 0:
        from hzd_core.gait import Gait

        gait = Gait.load(output)
        metrics = gait.metrics
        result.update({key: metrics.get(key) for key in ("objective", "iterations", "build_time", "solve_time",
                                                          "nlp_cache", "saltation_norm", "torque_cost",
                                                          "initial_point")})
        result["gait_file"] = str(output)
    else:
        result["error"] = (completed.stderr or completed.stdout).strip().splitlines()[-1:]
    return result


def amber_hzd_plan(repeat: int, warm_cache: Path, domain: int, folder: Path) -> dict:
    arguments = ["--robot", "amber3m", "--w1", "1", "--w2", "1"]
    cold = []
    for _ in range(repeat):                  # an empty NLP cache each time: the first run on a machine
        empty = Path(tempfile.mkdtemp(dir=folder, prefix="nlp_empty_"))
        cold.append(run_hzd_plan(arguments, empty, domain, folder, timeout=300))
    run_hzd_plan(arguments, warm_cache, domain, folder, timeout=300)       # fills the warm cache
    warm = [run_hzd_plan(arguments, warm_cache, domain, folder, timeout=300) for _ in range(repeat)]
    # (1, 1) is a gait library entry (one short solve from it); (1, 0.3) is between two (two solves)
    between = ["--robot", "amber3m", "--w1", "1", "--w2", "0.3"]
    off_grid = [run_hzd_plan(between, warm_cache, domain, folder, timeout=300) for _ in range(repeat)]
    return {"empty_nlp_cache": cold, "warm_nlp_cache": warm, "warm_nlp_cache_between_entries": off_grid}


# ---------------------------------------------------------------------- the planner node
def children_cpu_ticks(pid: int) -> int:
    """utime + stime (clock ticks) of a process's children: its solver processes and pool workers."""
    listed = subprocess.run(["pgrep", "-P", str(pid)], capture_output=True, text=True).stdout.split()
    total = 0
    for child in listed:
        try:
            fields = Path(f"/proc/{child}/stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        total += int(fields[11]) + int(fields[12])
    return total


def wait_until_idle(pid: int, timeout: float = 30.0) -> float:
    """Wait until the planner's children use (almost) no CPU for 0.5 s; the seconds waited."""
    start = time.monotonic()
    ticks = children_cpu_ticks(pid)
    while time.monotonic() - start < timeout:
        time.sleep(0.5)
        now = children_cpu_ticks(pid)
        if now - ticks <= 2:
            break
        ticks = now
    return time.monotonic() - start


class PlannerClient:
    """An rclpy node in the benchmark process that asks the planner by action or by service."""

    def __init__(self):
        import rclpy
        from rclpy.action import ActionClient
        from rclpy.node import Node

        from hzd_interfaces.action import PlanGait as PlanGaitAction
        from hzd_interfaces.srv import PlanGait

        rclpy.init()
        self.rclpy, self.Action, self.Service = rclpy, PlanGaitAction, PlanGait
        self.node = Node("bench_solver_speed")
        self.action = ActionClient(self.node, PlanGaitAction, "plan_gait")
        self.service = self.node.create_client(PlanGait, "plan_gait")

    def wait_for_planner(self, timeout: float) -> bool:
        return self.action.wait_for_server(timeout_sec=timeout) and self.service.wait_for_service(timeout_sec=timeout)

    def _spin_until(self, future, timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        while not future.done() and time.monotonic() < deadline:
            self.rclpy.spin_once(self.node, timeout_sec=0.01)
        return future.done()

    def by_action(self, w1: float, w2: float, timeout: float = 300.0) -> dict:
        goal = self.Action.Goal(robot="amber3m", w1=float(w1), w2=float(w2), time_limit=60.0)
        start = time.perf_counter()
        sent = self.action.send_goal_async(goal)
        if not self._spin_until(sent, timeout) or not sent.result().accepted:
            return {"w1": w1, "w2": w2, "round_trip": None, "success": False, "message": "goal not accepted"}
        outcome = sent.result().get_result_async()
        self._spin_until(outcome, timeout)
        wall = time.perf_counter() - start
        return self._answer(w1, w2, wall, outcome.result().result if outcome.done() else None)

    def by_service(self, w1: float, w2: float, timeout: float = 300.0) -> dict:
        request = self.Service.Request(robot="amber3m", w1=float(w1), w2=float(w2), time_limit=60.0)
        start = time.perf_counter()
        future = self.service.call_async(request)
        self._spin_until(future, timeout)
        wall = time.perf_counter() - start
        return self._answer(w1, w2, wall, future.result() if future.done() else None)

    @staticmethod
    def _answer(w1, w2, wall, result) -> dict:
        if result is None:
            return {"w1": w1, "w2": w2, "round_trip": wall, "success": False, "message": "no answer"}
        answer = {"w1": w1, "w2": w2, "round_trip": wall, "success": bool(result.success),
                  "from_cache": bool(result.from_cache), "message": result.message}
        if result.success:
            from hzd_planner.conversions import msg_to_gait

            metrics = msg_to_gait(result.gait).metrics
            answer["objective"] = _number(metrics.get("objective"))
            answer["iterations"] = metrics.get("iterations")
        return answer

    def close(self) -> None:
        self.node.destroy_node()
        self.rclpy.try_shutdown()


def _number(value):
    try:
        return float(value)
    except (TypeError, ValueError):
        return None


def start_planner(group, name: str, nlp_cache: Path, gait_cache: Path):
    command = executable("planner_node", "hzd_planner.node") + ["--ros-args", "-p", f"cache_dir:={gait_cache}"]
    start = time.perf_counter()
    process = group.start(name, command, HZD_NLP_CACHE_DIR=str(nlp_cache))
    if not group.wait_for_log(process, "serving /plan_gait", timeout=120):
        raise RuntimeError(f"planner did not start:\n{process.log()}")
    return process, time.perf_counter() - start


def first_request(client: PlannerClient, group, name: str, nlp_cache: Path, gait_cache: Path):
    """Start a planner and ask it for the (1, 1) gait the moment it serves: the figure is from "serving" to
    the answer (DDS discovery of the new node included), the round trip is from the goal's send."""
    process, startup = start_planner(group, name, nlp_cache, gait_cache)
    serving = time.perf_counter()
    assert client.wait_for_planner(60), process.log()
    discovery = time.perf_counter() - serving
    answer = client.by_action(1.0, 1.0)
    answer.update(from_serving=time.perf_counter() - serving, discovery=discovery)
    return process, {"startup": startup, "first_request": answer}


def planner_figures(client: PlannerClient, group, warm_cache: Path, folder: Path, domain: int) -> dict:
    figures = {}
    # A node on a machine with an empty NLP cache: its first request builds the NLP.
    empty = Path(tempfile.mkdtemp(dir=folder, prefix="nlp_empty_"))
    process, figures["empty_nlp_cache"] = first_request(client, group, "planner_empty_cache", empty,
                                                        folder / "gaits_a")
    process.stop()

    # The usual case: the NLP cache is warm (any earlier planner or hzd-plan run on this machine).
    process, figures["warm_nlp_cache"] = first_request(client, group, "planner", warm_cache, folder / "gaits_b")
    new_action, new_service = [], []
    for w1, w2 in NEW_GAITS_ACTION:
        wait_until_idle(process.popen.pid)
        new_action.append(client.by_action(w1, w2))
    for w1, w2 in NEW_GAITS_SERVICE:
        wait_until_idle(process.popen.pid)
        new_service.append(client.by_service(w1, w2))
    wait_until_idle(process.popen.pid)
    cached = client.by_service(1.0, 1.0)
    wait_until_idle(process.popen.pid)
    output = folder / "request_gait.yaml"
    command = executable("request_gait", "hzd_planner.client") + [
        "--w1", str(REQUEST_GAIT_WEIGHTS[0]), "--w2", str(REQUEST_GAIT_WEIGHTS[1]), "-o", str(output)]
    start = time.perf_counter()
    completed = subprocess.run(command, env=environment(warm_cache, domain), capture_output=True, text=True,
                               timeout=300)
    request_gait = {"w1": REQUEST_GAIT_WEIGHTS[0], "w2": REQUEST_GAIT_WEIGHTS[1],
                    "wall": time.perf_counter() - start, "exit": completed.returncode,
                    "planner_note": _solved_in(completed.stdout)}
    process.stop()
    figures["warm_nlp_cache"].update(new_gaits_action=new_action, new_gaits_service=new_service,
                                     cached_request=cached, request_gait_process=request_gait)
    return figures


def _solved_in(text: str):
    match = re.search(r"solved in ([0-9.]+) s", text)
    return float(match.group(1)) if match else None


def atalante_hzd_plan(subjects, weights, cold: bool, nlp_cache: Path, domain: int, folder: Path) -> list[dict]:
    """Fresh ``hzd-plan --robot atalante`` processes: the default path, and with ``cold`` the library off."""
    runs = []
    for subject in subjects:
        wearer = [] if subject == "empty" else ["--subject", *subject.split(",")]
        for w1, w2 in weights:
            arguments = ["--robot", "atalante", "--w1", repr(w1), "--w2", repr(w2), *wearer]
            run = {"w1": w1, "w2": w2, "subject": subject, "library": "default",
                   **run_hzd_plan(arguments, nlp_cache, domain, folder, timeout=1800)}
            runs.append(run)
            print(f"  atalante {subject} ({w1:g}, {w2:g}): {run['wall']:.1f} s, {run.get('iterations')} it, "
                  f"from {run.get('initial_point')}", flush=True)
            if cold:
                reference = {"w1": w1, "w2": w2, "subject": subject, "library": "off",
                             **run_hzd_plan(arguments, nlp_cache, domain, folder, timeout=3600,
                                            HZD_ATALANTE_LIBRARY="off")}
                runs.append(reference)
                print(f"  atalante {subject} ({w1:g}, {w2:g}), library off: {reference['wall']:.1f} s, "
                      f"{reference.get('iterations')} it", flush=True)
                if run["exit"] == 0 and reference["exit"] == 0:
                    run.update(_difference(run, reference))
    return runs


def _difference(run: dict, reference: dict) -> dict:
    """Relative objective difference and the largest node-state (q, dq) difference of two gait files."""
    import numpy as np

    from hzd_core.gait import Gait

    a, b = Gait.load(run["gait_file"]).trajectory, Gait.load(reference["gait_file"]).trajectory
    states = max(float(np.abs(np.asarray(a[key]) - np.asarray(b[key])).max()) for key in ("q", "dq"))
    relative = abs(run["objective"] - reference["objective"]) / max(abs(reference["objective"]), 1e-300)
    return {"cold_objective_relative": relative, "cold_state_difference": states,
            "cold_iterations": reference.get("iterations"), "cold_wall": reference["wall"]}


# ---------------------------------------------------------------------- report
def report(results: dict) -> None:
    rows = []
    plan = results.get("hzd_plan_amber", {})
    for label, key in (("(1, 1), empty NLP cache", "empty_nlp_cache"), ("(1, 1), warm NLP cache", "warm_nlp_cache"),
                       ("(1, 0.3), warm NLP cache", "warm_nlp_cache_between_entries")):
        if key not in plan:
            continue
        walls = [run["wall"] for run in plan[key]]
        first = plan[key][-1]
        rows.append((f"hzd-plan amber3m {label}", _seconds(statistics.median(walls)),
                     f"min {min(walls):.2f} s of {len(walls)}; build {first.get('build_time', 0):.2f} s, "
                     f"solve {first.get('solve_time', 0):.2f} s, {first.get('iterations')} it, "
                     f"objective {first.get('objective')}; from {first.get('initial_point')}",
                     "< 1.5 s" if key != "warm_nlp_cache_between_entries" else ""))
    planner = results.get("planner", {})
    for label, key in (("empty NLP cache", "empty_nlp_cache"), ("warm NLP cache", "warm_nlp_cache")):
        if key not in planner:
            continue
        entry = planner[key]
        rows.append((f"planner_node start to serving, {label}", _seconds(entry["startup"]), "", ""))
        first = entry["first_request"]
        rows.append((f"planner first request (1, 1) by action, {label}", _seconds(first.get("from_serving")),
                     f"from 'serving': discovery {first.get('discovery', 0):.2f} s, round trip "
                     f"{first['round_trip']:.2f} s; {_answer_note(first)}", "< 3 s"))
    warm = planner.get("warm_nlp_cache", {})
    for kind in ("action", "service"):
        for answer in warm.get(f"new_gaits_{kind}", []):
            rows.append((f"warm planner, new gait ({answer['w1']:g}, {answer['w2']:g}) by {kind}",
                         _seconds(answer["round_trip"]), _answer_note(answer), "< 1 s"))
    if "cached_request" in warm:
        rows.append(("warm planner, cached gait (1, 1) by service", _seconds(warm["cached_request"]["round_trip"]),
                     _answer_note(warm["cached_request"]), ""))
    if "request_gait_process" in warm:
        entry = warm["request_gait_process"]
        rows.append((f"request_gait process, new gait ({entry['w1']:g}, {entry['w2']:g})", _seconds(entry["wall"]),
                     f"exit {entry['exit']}; planner solved it in {entry['planner_note']} s", ""))
    for run in results.get("hzd_plan_atalante", []):
        same = ""
        if run.get("cold_objective_relative") is not None:
            same = (f"; vs cold: objective {run['cold_objective_relative']:.1e} relative, states "
                    f"{run['cold_state_difference']:.1e}")
        rows.append((f"hzd-plan atalante ({run['w1']:g}, {run['w2']:g}) {run['subject']}"
                     f"{', library off' if run.get('library') == 'off' else ''}", _seconds(run["wall"]),
                     f"exit {run['exit']}, {run.get('iterations')} it, build {run.get('build_time') or 0:.1f} s, "
                     f"objective {run.get('objective')}, from {run.get('initial_point')}{same}, "
                     f"load {run['load_after']:.1f}", "< 15 s" if run["w2"] < 1 else "< 30 s"))
    width = max(len(row[0]) for row in rows)
    print(f"\n{'figure':<{width}}  {'wall':>8}  {'target':>7}  notes")
    print("-" * (width + 40))
    for name, wall, notes, target in rows:
        print(f"{name:<{width}}  {wall:>8}  {target:>7}  {notes}")


def _seconds(value) -> str:
    return "n/a" if value is None else f"{value:.2f} s"


def _answer_note(answer: dict) -> str:
    if not answer.get("success"):
        return f"FAILED: {answer.get('message')}"
    cached = " (from cache)" if answer.get("from_cache") else ""
    return f"{answer.get('iterations')} it, objective {answer.get('objective')}{cached}"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeat", type=int, default=3, help="fresh hzd-plan processes per figure (median)")
    parser.add_argument("--atalante", action="store_true", help="also the Atalante hzd-plan figures (minutes)")
    parser.add_argument("--no-planner", action="store_true", help="skip the planner node figures")
    parser.add_argument("--no-amber", action="store_true", help="skip the AMBER hzd-plan figures (and the planner's)")
    parser.add_argument("--atalante-cold", action="store_true",
                        help="with --atalante: also each Atalante process with the gait library off (minutes each)")
    parser.add_argument("--atalante-subjects", nargs="+", default=ATALANTE_SUBJECTS,
                        help="'empty' or HEIGHT,MASS (default %(default)s)")
    parser.add_argument("--atalante-weights", nargs="+", default=[f"{w1:g},{w2:g}" for w1, w2 in ATALANTE_WEIGHTS],
                        help="W1,W2 pairs (default %(default)s)")
    parser.add_argument("--domain", type=int, default=None,
                        help="ROS domain for the planner and this client (default: one from the process id)")
    parser.add_argument("--json", type=Path, default=Path(tempfile.gettempdir()) / "bench_solver_speed.json",
                        help="write the results here (default %(default)s)")
    parser.add_argument("--modules", action="store_true",
                        help="run `python -m hzd_planner.cli` etc. instead of the installed scripts, e.g. to measure "
                             "another checkout: PYTHONPATH=OTHER/src/hzd_core:OTHER/src/hzd_planner:$PYTHONPATH")
    args = parser.parse_args()
    global USE_MODULES
    USE_MODULES = args.modules
    domain = args.domain if args.domain is not None else 10 + os.getpid() % 90
    # this process's rclpy client joins the planner's domain, on this machine only
    os.environ.update(ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")

    import hzd_core

    results = {"machine_before": describe_machine(), "domain": domain, "hzd_core": str(Path(hzd_core.__file__).parent)}
    print(f"machine: {results['machine_before']}\ncode: {results['hzd_core']}")
    with tempfile.TemporaryDirectory(prefix="bench_solver_speed_") as name:
        folder = Path(name)
        warm_cache = folder / "nlp_warm"
        if not args.no_amber:
            results["hzd_plan_amber"] = amber_hzd_plan(max(1, args.repeat), warm_cache, domain, folder)
        if not args.no_planner and not args.no_amber:
            from hzd_bringup.processes import ProcessGroup

            client = PlannerClient()
            try:
                with ProcessGroup(folder / "logs", ROS_DOMAIN_ID=domain) as group:
                    results["planner"] = planner_figures(client, group, warm_cache, folder, domain)
            finally:
                client.close()
        if args.atalante:
            weights = [tuple(float(v) for v in pair.split(",")) for pair in args.atalante_weights]
            results["hzd_plan_atalante"] = atalante_hzd_plan(args.atalante_subjects, weights, args.atalante_cold,
                                                             warm_cache, domain, folder)
    results["machine_after"] = describe_machine()
    report(results)
    print(f"\nmachine after: {results['machine_after']}")
    args.json.write_text(json.dumps(results, indent=1, default=str))
    print(f"results: {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
