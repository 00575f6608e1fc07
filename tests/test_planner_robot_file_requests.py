"""A plan request that names a robot file is a path on the planner's machine chosen by a client: whatever is
there (a symlink loop, a FIFO, /dev/zero, YAML nested past the parser's recursion, a robot named with capitals),
planner_node answers it at once with one line, and keeps serving. One planner for the module, under an
address-space limit, so that a request that made it read without end fails with MemoryError, not the machine."""

from __future__ import annotations

import os
import subprocess

import pytest
import rclpy
from support import ProcessGroup, python_module, robot_file_request, ros_environment
from walker_robot import robot_file_data, write_robot

from hzd_interfaces.action import PlanGait as PlanGaitAction
from hzd_interfaces.srv import PlanGait
from hzd_planner.client import call

ADDRESS_SPACE = 8 * 1024 ** 3          # bytes: far above a planner's need, far below the machine's memory
ANSWER_WITHIN = 60.0                   # s: bounds a hang only (a refusal is answered in well under a second)


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    return tmp_path_factory.mktemp("robot_file_requests")


@pytest.fixture(scope="module")
def planner(folder):
    group = ProcessGroup(folder / "logs", HZD_CACHE_DIR=folder / "hzd_cache")
    limited = ["bash", "-c", f'ulimit -v {ADDRESS_SPACE // 1024} && exec "$@"', "planner",
               *python_module("hzd_planner.node", "--ros-args", "-p", f"cache_dir:={folder / 'cache'}")]
    process = group.start("planner", limited)
    assert group.wait_for_log(process, "serving /plan_gait", timeout=120), process.log()
    yield process
    group.stop_all()


@pytest.fixture(scope="module")
def client_node():
    rclpy.init()
    node = rclpy.create_node("test_robot_file_requests")
    yield node
    node.destroy_node()
    rclpy.try_shutdown()



def refusal(planner, client_node, request) -> str:
    """The planner's answer to ``request``, which must be a refusal, while it keeps running."""
    answer = call(client_node, "plan_gait", request, wait=60, timeout=ANSWER_WITHIN)
    assert not answer.success and answer.message.startswith("invalid request: "), answer.message
    assert "\n" not in answer.message, answer.message
    assert planner.running, planner.log()[-3000:]
    return answer.message


def test_a_symlink_loop_is_refused(planner, client_node, folder):
    loop = folder / "loop.robot.yaml"
    os.symlink(folder / "loop-back.robot.yaml", loop)
    os.symlink(loop, folder / "loop-back.robot.yaml")
    assert str(loop) in refusal(planner, client_node, robot_file_request(loop))


def test_a_fifo_is_refused_without_waiting_for_a_writer(planner, client_node, folder):
    fifo = folder / "fifo.robot.yaml"
    os.mkfifo(fifo)
    assert "not a regular file" in refusal(planner, client_node, robot_file_request(fifo))


def test_dev_zero_behind_a_robot_files_name_is_refused(planner, client_node, folder):
    zero = folder / "zero.robot.yaml"
    os.symlink("/dev/zero", zero)
    assert "not a regular file" in refusal(planner, client_node, robot_file_request(zero))


def test_a_directory_is_refused(planner, client_node, folder):
    assert str(folder) in refusal(planner, client_node, robot_file_request(folder))


def test_a_file_too_large_for_a_robot_file_is_refused(planner, client_node, folder):
    large = folder / "large.robot.yaml"
    large.write_bytes(b"#" * (2 * 1024 * 1024))
    assert "bytes" in refusal(planner, client_node, robot_file_request(large))


def test_yaml_nested_past_the_parsers_recursion_is_refused(planner, client_node, folder):
    deep = folder / "deep.robot.yaml"
    deep.write_text("[" * 100_000)
    assert str(deep) in refusal(planner, client_node, robot_file_request(deep))


def test_a_goal_naming_a_symlink_loop_is_answered_and_the_action_keeps_serving(planner, client_node, folder):
    loop = folder / "goal-loop.robot.yaml"
    os.symlink(loop, loop)
    client = rclpy.action.ActionClient(client_node, PlanGaitAction, "plan_gait")
    try:
        assert client.wait_for_server(timeout_sec=60)
        result = goal_result(client_node, client, PlanGaitAction.Goal(robot_file=str(loop), w1=1.0, w2=1.0,
                                                                      time_limit=60.0))
    finally:
        client.destroy()
    assert result is not None and not result.success, planner.log()[-3000:]
    assert result.message.startswith("invalid request: ") and str(loop) in result.message, result.message
    assert planner.running, planner.log()[-3000:]


def goal_result(node, client, goal):
    """The result of ``goal`` (accepted, then answered: the action answers an invalid goal in its result), or
    None when none came within ANSWER_WITHIN."""
    sent = client.send_goal_async(goal)
    rclpy.spin_until_future_complete(node, sent, timeout_sec=ANSWER_WITHIN)
    if not sent.done() or not sent.result().accepted:
        return None
    outcome = sent.result().get_result_async()
    rclpy.spin_until_future_complete(node, outcome, timeout_sec=ANSWER_WITHIN)
    return outcome.result().result if outcome.done() else None


def test_a_robot_named_with_capitals_is_refused_with_the_name_to_give_it(planner, client_node, folder):
    """Requests name robots in lowercase (request_fields lowercases ``robot``): a robot file whose robot is named
    with capitals is refused with the name to give it, as planner_node's robot_files parameter refuses it,
    whether the request names the robot too or not."""
    capitals = write_robot(folder / "capitals", robot_file_data("CapWalker"))
    for request in (robot_file_request(capitals, robot="CapWalker"), robot_file_request(capitals)):
        assert "name it 'capwalker'" in refusal(planner, client_node, request)


def test_a_robot_whose_derived_parameter_file_was_removed_is_refused(planner, client_node, folder):
    """A request by name for a robot an earlier request loaded, after its parameter file was removed from
    $HZD_CACHE_DIR/robots (a cache folder, cleaned by whoever likes): refused, saying what to send."""
    robot_file = write_robot(folder / "derived", robot_file_data("derivedwalker"))
    # loaded, registered, not solved
    assert "w1" in refusal(planner, client_node, robot_file_request(robot_file, w1=-1.0))
    for derived in (folder / "hzd_cache" / "robots").glob("derivedwalker-*.yaml"):
        derived.unlink()
    by_name = PlanGait.Request(robot="derivedwalker", w1=1.0, w2=1.0, time_limit=60.0)
    assert "robot_file" in refusal(planner, client_node, by_name)


def test_a_robot_an_earlier_request_loaded_is_planned_by_name_in_a_solver_process_that_never_read_it(
        planner, client_node, folder):
    """Once a request brought a robot file, a request may name its robot alone (PlanGait.srv): the solver process
    that takes it reads the robot file too. The time limit (1 ns) stops IPOPT before its first iteration: the
    answer says the solve ran on that robot, not that the solver process did not know it."""
    robot_file = write_robot(folder / "named", robot_file_data("namedwalker"))
    # loaded, registered, not solved
    assert "w1" in refusal(planner, client_node, robot_file_request(robot_file, w1=-1.0))
    by_name = PlanGait.Request(robot="namedwalker", w1=1.0, w2=1.0, time_limit=1e-9)
    answer = call(client_node, "plan_gait", by_name, wait=60, timeout=300)
    assert not answer.success and "Maximum_WallTime_Exceeded" in answer.message, answer.message
    assert planner.running, planner.log()[-3000:]


@pytest.mark.parametrize("robot", [[], ["--robot", "tmpwalker"]], ids=["file only", "file and robot"])
def test_request_gait_checks_the_robot_file_here_before_asking(folder, robot):
    """request_gait --robot-file loads the file itself (it writes the gait the planner answers): a bad one is
    refused in one line naming the file, exit 2, before any planner is asked, whether --robot names it too or not."""
    fifo = folder / f"client-{len(robot)}.robot.yaml"
    os.mkfifo(fifo)
    client = subprocess.run(python_module("hzd_planner.client", "--robot-file", fifo, *robot, "--wait", "1"),
                            capture_output=True, text=True, timeout=ANSWER_WITHIN, env=ros_environment())
    assert client.returncode == 2, client.stderr
    assert client.stderr.strip() == f"error: {fifo}: not a regular file (a robot file is a YAML file of a few kB)", (
        client.stderr)


def test_hzd_plan_refuses_a_symlink_loop_in_one_line(folder):
    loop = folder / "cli-loop.robot.yaml"
    os.symlink(loop, loop)
    cli = subprocess.run(python_module("hzd_planner.cli", "--robot-file", loop, "-o", folder / "cli.yaml"),
                         capture_output=True, text=True, timeout=ANSWER_WITHIN, env=ros_environment())
    assert cli.returncode == 2 and "Traceback" not in cli.stderr, cli.stderr
    assert cli.stderr.strip().splitlines()[-1].endswith(f"error: {loop}: cannot read the robot file: "
                                                        "Too many levels of symbolic links"), cli.stderr
