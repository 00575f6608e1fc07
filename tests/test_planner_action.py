"""The plan_gait action from other processes: feedback, cancel that frees the CPU, a solve that succeeds; the
queue limit counting waiting goals; a flood of 100 goals from 5 clients, each answered; request_gait's exit
status."""

from __future__ import annotations

import json
import signal
import subprocess
import time

import rclpy
from action_msgs.msg import GoalStatus
from rcl_interfaces.srv import SetParameters
from rclpy.action import ActionClient
from rclpy.node import Node
from rclpy.parameter import Parameter
from support import python_module, start_planner

from hzd_core.gait import Gait
from hzd_interfaces.action import PlanGait
from hzd_planner.conversions import msg_to_gait
from hzd_planner.flood import FloodSettings, flood, summary

LONG_GOAL = dict(robot="atalante", w1=1e-6, w2=1e6, time_limit=600.0)   # minutes of IPOPT: runs while we look


def cpu_ticks_of_children(pid: int) -> int:
    """utime + stime of the planner's child processes (its solver processes and pool workers)."""
    result = subprocess.run(["pgrep", "-P", str(pid)], capture_output=True, text=True)
    total = 0
    for child in result.stdout.split():
        try:
            fields = open(f"/proc/{child}/stat").read().rsplit(")", 1)[1].split()
        except FileNotFoundError:
            continue
        total += int(fields[11]) + int(fields[12])
    return total


def children_go_quiet(pid: int, timeout: float, window: float = 1.0, ticks: int = 5) -> bool:
    """Whether, within ``timeout``, the planner's child processes use at most ``ticks`` CPU ticks (10 ms each) in
    one ``window``: a cancelled solve left running burns a core (100 ticks a second) in every window, while the
    spare solver process the planner starts in its place goes quiet once it has imported, however slow the
    machine."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        before = cpu_ticks_of_children(pid)
        time.sleep(window)
        if cpu_ticks_of_children(pid) - before <= ticks:
            return True
    return False


def spin_until(node, predicate, timeout: float) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and not predicate():
        rclpy.spin_once(node, timeout_sec=0.05)
    return predicate()


def test_an_atalante_goal_is_cancelled_then_an_amber_goal_succeeds(processes, tmp_path):
    planner = processes.start("planner", python_module("hzd_planner.node", "--ros-args", "-p",
                                                       f"cache_dir:={tmp_path / 'cache'}"))
    assert processes.wait_for_log(planner, "serving /plan_gait", timeout=60), planner.log()
    rclpy.init()
    node = Node("plan_gait_action_probe")
    try:
        client = ActionClient(node, PlanGait, "plan_gait")
        assert client.wait_for_server(timeout_sec=30)
        feedback = []
        goal = PlanGait.Goal(robot="atalante", w1=1e-6, w2=1e6, time_limit=600.0)
        sent = client.send_goal_async(goal, feedback_callback=lambda message: feedback.append(message.feedback))
        assert spin_until(node, sent.done, 30) and sent.result().accepted
        handle = sent.result()
        spin_until(node, lambda: False, 3.0)                          # let it work for 3 s
        assert feedback and feedback[-1].state in ("starting", "solving"), [f.state for f in feedback]
        cancel = handle.cancel_goal_async()
        assert spin_until(node, cancel.done, 10)
        outcome = handle.get_result_async()
        assert spin_until(node, outcome.done, 10)
        assert outcome.result().status == GoalStatus.STATUS_CANCELED, outcome.result()
        assert children_go_quiet(planner.popen.pid, timeout=30.0), "a solver process still uses the CPU"

        amber = client.send_goal_async(PlanGait.Goal(robot="amber3m", w1=1.0, w2=1.0, time_limit=120.0))
        assert spin_until(node, amber.done, 30) and amber.result().accepted
        done = amber.result().get_result_async()
        assert spin_until(node, done.done, 240)
        assert done.result().status == GoalStatus.STATUS_SUCCEEDED, done.result().result.message
        gait = msg_to_gait(done.result().result.gait)
        assert isinstance(gait, Gait) and gait.metrics["saltation_norm"] > 1.0
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    assert planner.running, planner.log()


def set_parameter(node, name: str, value):
    client = node.create_client(SetParameters, "/hzd_planner/set_parameters")
    assert client.wait_for_service(timeout_sec=30)
    future = client.call_async(SetParameters.Request(parameters=[Parameter(name, value=value).to_parameter_msg()]))
    assert spin_until(node, future.done, 30)
    return future.result().results[0]


def test_max_queued_solves_counts_waiting_goals_and_changes_at_runtime(processes, tmp_path):
    """max_queued_solves 2: a running and a waiting goal fill it, a third goal is rejected at once (the waiting
    one counts); cancelled while waiting, the second ends CANCELED and frees its place; -5 at runtime is
    refused with the range, 1 is taken and holds for the next goal."""
    planner = start_planner(processes, tmp_path, "max_queued_solves:=2")
    rclpy.init()
    node = Node("plan_gait_limit_probe")
    try:
        client = ActionClient(node, PlanGait, "plan_gait")
        assert client.wait_for_server(timeout_sec=30)

        def send(**fields):
            sent = client.send_goal_async(PlanGait.Goal(**fields))
            assert spin_until(node, sent.done, 30), "a goal got no answer"
            return sent.result()

        running = send(**LONG_GOAL)
        waiting = send(**{**LONG_GOAL, "w1": 2e-6})
        assert running.accepted and waiting.accepted
        assert not send(**{**LONG_GOAL, "w1": 3e-6}).accepted, "a third goal was accepted beyond max_queued_solves 2"
        assert processes.wait_for_log(planner, "2 solves running or queued (max_queued_solves 2)", timeout=10)

        cancelled, outcome = waiting.cancel_goal_async(), waiting.get_result_async()
        assert spin_until(node, lambda: cancelled.done() and outcome.done(), 30)
        assert outcome.result().status == GoalStatus.STATUS_CANCELED, outcome.result().result.message
        assert outcome.result().result.message == "cancelled while queued"
        third = send(**{**LONG_GOAL, "w1": 3e-6})
        assert third.accepted, "the place of the cancelled goal was not freed"

        refused = set_parameter(node, "max_queued_solves", -5)
        assert not refused.successful and "max_queued_solves" in refused.reason and "Min: 1" in refused.reason
        assert set_parameter(node, "max_queued_solves", 1).successful
        third.cancel_goal_async()
        third_done = third.get_result_async()
        assert spin_until(node, third_done.done, 30)
        assert not send(**{**LONG_GOAL, "w1": 4e-6}).accepted, "max_queued_solves 1 (1 running) did not hold"
        running.cancel_goal_async()
        done = running.get_result_async()
        assert spin_until(node, done.done, 30) and done.result().status == GoalStatus.STATUS_CANCELED
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    assert planner.running, planner.log()


def test_a_flood_of_100_goals_from_5_clients_is_answered(processes, tmp_path):
    """100 distinct AMBER goals sent at once by 5 client processes, every other accepted goal cancelled at once,
    service calls in between, against the default max_queued_solves (4): every goal is accepted or rejected,
    every accepted goal gets its result, every cancel and service call its answer; no client hangs (the
    bound only catches a hang). The latencies are printed: benchmarks/bench_planner_flood.py reports them."""
    planner = start_planner(processes, tmp_path)
    records = flood(5, FloodSettings(goals_per_client=20, hang_after=240.0))
    figures = summary(records)
    print("plan_gait flood:", json.dumps(figures))
    assert not figures["errors"], figures["errors"]
    assert figures["goals"] == 100 and figures["unanswered_goals"] == 0, figures
    assert figures["missing_results"] == 0 and figures["unanswered_services"] == 0, figures
    assert 4 <= figures["accepted"] < 100 and figures["rejected"] > 0, figures
    assert figures["canceled"] >= 2 and figures["succeeded"] + figures["canceled"] == figures["accepted"], figures
    assert planner.running, planner.log()
    assert "Traceback" not in planner.log(), planner.log()
    assert planner.stop() == 0 and "Traceback" not in planner.log(), planner.log()     # SIGINT after a flood


def test_request_gait_exit_codes_no_planner_invalid_request_and_ctrl_c(processes, tmp_path):
    """request_gait: 2 when nobody serves the action or the service, 2 for an invalid request by either;
    Ctrl-C cancels the goal and exits 3."""
    lonely = processes.start("lonely", python_module("hzd_planner.client", "--wait", "1", "--robot", "amber3m"))
    assert lonely.popen.wait(timeout=60) == 2 and "no plan_gait action server" in lonely.log(), lonely.log()
    alone = processes.start("alone", python_module("hzd_planner.client", "--wait", "1", "--use-service"))
    assert alone.popen.wait(timeout=60) == 2 and "no plan_gait service" in alone.log(), alone.log()

    # the exoskeleton's cold path (no gait library: hundreds of iterations) is still solving when Ctrl-C comes,
    # however fast the machine: the cancel, not the solve, ends the goal
    planner = start_planner(processes, tmp_path, HZD_ATALANTE_LIBRARY="off")
    for how in ((), ("--use-service",)):
        invalid = processes.start("invalid", python_module("hzd_planner.client", "--w1", "-1", *how))
        assert invalid.popen.wait(timeout=60) == 2, invalid.log()
        assert "invalid request" in invalid.log() and "w1" in invalid.log(), invalid.log()
    client = processes.start("client", python_module("hzd_planner.client", "--robot", "atalante", "--w1", "1e-6",
                                                     "--w2", "1e6"))
    assert processes.wait_for_log(client, "iteration", timeout=120), client.log()     # the solve is running
    client.popen.send_signal(signal.SIGINT)
    assert client.popen.wait(timeout=30) == 3, client.log()
    assert "cancelled" in client.log()
    assert processes.wait_for_log(planner, "cancelled", timeout=10), planner.log()
    assert planner.running
