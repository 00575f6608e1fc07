"""The plan_gait action from another process: feedback, cancel that frees the CPU, then a solve that succeeds."""

from __future__ import annotations

import subprocess
import time

import rclpy
from action_msgs.msg import GoalStatus
from rclpy.action import ActionClient
from rclpy.node import Node
from support import python_module

from hzd_core.gait import Gait
from hzd_interfaces.action import PlanGait
from hzd_planner.conversions import msg_to_gait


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
        time.sleep(1.0)
        before = cpu_ticks_of_children(planner.popen.pid)
        time.sleep(1.0)
        assert cpu_ticks_of_children(planner.popen.pid) - before <= 5, "a solver process still uses the CPU"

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


def test_request_gait_exit_codes_no_planner_and_ctrl_c(processes, tmp_path):
    """request_gait: 2 when nobody serves the action; Ctrl-C cancels the goal and exits 3."""
    import signal

    lonely = processes.start("lonely", python_module("hzd_planner.client", "--wait", "1", "--robot", "amber3m"))
    assert lonely.popen.wait(timeout=60) == 2 and "no plan_gait action server" in lonely.log(), lonely.log()

    planner = processes.start("planner", python_module("hzd_planner.node", "--ros-args", "-p",
                                                       f"cache_dir:={tmp_path / 'cache'}"))
    assert processes.wait_for_log(planner, "serving /plan_gait", timeout=60), planner.log()
    client = processes.start("client", python_module("hzd_planner.client", "--robot", "atalante", "--w1", "1e-6",
                                                     "--w2", "1e6"))
    assert processes.wait_for_log(client, "Ctrl-C cancels", timeout=60), client.log()
    time.sleep(3.0)
    client.popen.send_signal(signal.SIGINT)
    assert client.popen.wait(timeout=30) == 3, client.log()
    assert "cancelled" in client.log()
    assert processes.wait_for_log(planner, "cancelled", timeout=10), planner.log()
    assert planner.running
