"""Your robot through the ROS graph: a planar biped whose URDF and robot file this test writes into a temporary
folder (tests/walker_robot.py; no packaged robot) is planned by planner_node (``robot_files``), driven by
controller_node (``robot_file:=``) over AMBER-3M's motor-board protocol, and simulated in MuJoCo by sim_board
(``--robot-file``) from the same robot file: it walks ten steps and stays up. A gait planned before the URDF
was edited is refused at configure, and a bad robot file stops each program with one line naming the file and
the key."""

from __future__ import annotations

import hashlib
import json
import subprocess

import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import UInt32
from support import python_module, robot_file_request, ros_environment, start_planner, start_walking_amber
from walker_robot import NAME, robot_file_data, walker_urdf, write_robot

from hzd_core.evaluation.engines import FALL_PITCH
from hzd_core.gait import Gait
from hzd_core.udp import free_udp_port
from hzd_planner.client import call
from hzd_planner.conversions import msg_to_gait

STEPS = 10
LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
EXIT_TIMEOUT = 120.0          # s: bounds a hang only (a program that refuses its input exits within seconds)


@pytest.fixture(autouse=True)
def cache_dir(tmp_path, monkeypatch):
    """Every program's derived parameter files ($HZD_CACHE_DIR/robots) in this test's folder."""
    monkeypatch.setenv("HZD_CACHE_DIR", str(tmp_path / "hzd_cache"))


def request_gait(processes, output, *options):
    """A plan_gait request for the robot file's robot, as a user makes it; the gait file it wrote."""
    client = processes.start("request_gait", python_module("hzd_planner.client", "--robot", NAME, "--wait", "60",
                                                           "-o", output, *options))
    assert client.popen.wait(timeout=600) == 0, client.log()[-3000:]
    return Gait.load(output)


def test_the_planner_node_plans_it_and_controller_node_walks_it_ten_steps(processes, graph, tmp_path):
    robot_file = write_robot(tmp_path / "robot")
    planner = start_planner(processes, tmp_path, f"robot_files:=['{robot_file}']")
    assert f"robot {NAME} from robot file {robot_file}" in planner.log()
    gait = request_gait(processes, tmp_path / "gait.yaml")          # the action: a solver process of its own
    assert gait.robot == NAME and gait.metrics["robot_file"]["file"] == str(robot_file)
    other = request_gait(processes, tmp_path / "other.yaml", "--w2", "2", "--use-service")     # the service's pool
    assert other.robot == NAME and other.weights["w2"] == 2.0
    planner.stop()

    controller, board = start_walking_amber(processes, tmp_path, f"robot_file:={robot_file}",
                                            gait=tmp_path / "gait.yaml", board_arguments=("--robot-file", robot_file))
    node, executor = graph
    steps, modes = [0], set()
    node.create_subscription(UInt32, "/controller/step_count", lambda m: steps.__setitem__(0, m.data), LATCHED)
    node.create_subscription(DiagnosticArray, "/diagnostics", lambda m: modes.update(
        item.value for status in m.status for item in status.values if item.key == "mode"), 10)
    for _ in range(int(120 / 0.05)):           # bounds a hang: ten 0.4 s steps take a few seconds
        executor.spin_once(timeout_sec=0.05)
        if steps[0] >= STEPS or not (controller.running and board.running) or "damping" in modes:
            break
    assert steps[0] >= STEPS and "damping" not in modes, (steps[0], modes, controller.log()[-3000:],
                                                          board.log()[-2000:])
    assert board.stop() == 0 and controller.stop() == 0, controller.log()[-3000:] + board.log()[-2000:]

    summary = json.loads((tmp_path / "sim.json").read_text())
    assert summary["robot"] == NAME                        # MuJoCo simulated the robot file's robot, not AMBER-3M
    x, z, pitch = summary["driven_pose"]["q"][:3]          # when the controller last drove it: up, and forward
    hip_height = gait.post_impact_q[1]
    assert z > 0.9 * hip_height and abs(pitch) < FALL_PITCH, (summary["driven_pose"], hip_height)
    step_length = gait.metrics["step_length"]
    assert x > 0.5 * STEPS * step_length, (x, step_length)
    assert summary["commands_applied"] > 1000, summary


def plan(robot_file, output):
    """hzd-plan --robot-file, as a user runs it."""
    result = subprocess.run(python_module("hzd_planner.cli", "--robot-file", robot_file, "-o", output, "-q"),
                            env=ros_environment(), capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stdout + result.stderr


def wait_exit(process) -> int:
    return process.popen.wait(timeout=EXIT_TIMEOUT)


def refusal_lines(process, program: str) -> list[str]:
    return [line for line in process.log().splitlines() if line.startswith(f"{program}: ")]


def test_a_gait_planned_before_the_urdf_was_edited_is_refused_at_configure(processes, tmp_path):
    robot_file = write_robot(tmp_path / "robot")
    plan(robot_file, tmp_path / "gait.yaml")
    urdf = robot_file.parent / "walker.urdf"
    urdf.write_text(walker_urdf().replace('<mass value="8.0"/>', '<mass value="8.2"/>'))    # a heavier torso
    controller = processes.start("controller", python_module(
        "hzd_controller.node", "--ros-args", "-p", f"gait_file:={tmp_path / 'gait.yaml'}",
        "-p", f"robot_file:={robot_file}", "-p", f"board_port:={free_udp_port()}",
        "-p", f"local_port:={free_udp_port()}"))
    assert wait_exit(controller) == 2, controller.log()[-3000:]
    [line] = refusal_lines(controller, "controller_node")
    assert f"{robot_file}: urdf: {urdf} (sha256 " in line and "is not the one the gait was planned on" in line, line
    assert "plan the gait again" in line


BAD_ROBOT_FILE = ("legs.left.knee", "l_kne")      # a joint name the URDF does not have


def bad_robot_file(tmp_path):
    data = robot_file_data()
    data["legs"]["left"]["knee"] = BAD_ROBOT_FILE[1]
    return write_robot(tmp_path / "bad_robot", data)


PROGRAMS = {
    "planner_node": lambda path, tmp_path: python_module(
        "hzd_planner.node", "--ros-args", "-p", f"cache_dir:={tmp_path / 'cache'}", "-p", f"robot_files:=['{path}']"),
    "controller_node": lambda path, tmp_path: python_module(
        "hzd_controller.node", "--ros-args", "-p", "gait_file:=unused.yaml", "-p", f"robot_file:={path}"),
    "sim_board": lambda path, tmp_path: python_module("amber_driver.sim_board", "--board-port", "0",
                                                      "--robot-file", path),
}


@pytest.mark.parametrize("program", sorted(PROGRAMS))
def test_a_bad_robot_file_stops_each_program_with_one_line_naming_it(processes, tmp_path, program):
    path = bad_robot_file(tmp_path)
    process = processes.start(program, PROGRAMS[program](path, tmp_path))
    assert wait_exit(process) == 2, process.log()[-3000:]
    [line] = refusal_lines(process, program)
    assert f"{path}: " in line and "'l_kne'" in line, line
    assert "Traceback" not in process.log(), process.log()[-3000:]


@pytest.fixture
def client_node():
    rclpy.init()
    node = rclpy.create_node("test_robot_file_client")
    yield node
    node.destroy_node()
    rclpy.try_shutdown()



def sha256_of(path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def test_a_plan_request_that_names_the_robot_file_plans_its_robot(processes, tmp_path, client_node):
    """No robot_files parameter: the action goal and the service request bring the robot file themselves, the
    gait message carries its hashes, and a bad robot file in a request is answered, not fatal."""
    robot_file = write_robot(tmp_path / "robot")
    urdf = robot_file.parent / "walker.urdf"
    planner = start_planner(processes, tmp_path)
    client = processes.start("request_gait", python_module(
        "hzd_planner.client", "--robot-file", robot_file, "--wait", "60", "-o", tmp_path / "gait.yaml"))
    assert client.popen.wait(timeout=600) == 0, client.log()[-3000:]
    gait = Gait.load(tmp_path / "gait.yaml")
    assert gait.robot == NAME and gait.metrics["robot_file"] == {
        "file": str(robot_file), "sha256": sha256_of(robot_file), "urdf": str(urdf), "urdf_sha256": sha256_of(urdf)}

    served = call(client_node, "plan_gait", robot_file_request(robot_file), wait=30, timeout=60)
    assert served.success and served.from_cache, served.message       # the same gait: the same key
    message = served.gait
    assert (message.robot, message.robot_file, message.robot_file_sha256, message.urdf, message.urdf_sha256) == (
        NAME, str(robot_file), sha256_of(robot_file), str(urdf), sha256_of(urdf))
    assert msg_to_gait(message).metrics["robot_file"] == gait.metrics["robot_file"]

    malformed = write_robot(tmp_path / "malformed", {**robot_file_data("otherwalker"), "legs": "both"})
    refusals = {
        "a relative path": (robot_file_request("robot/tmpwalker.robot.yaml"), "not an absolute path"),
        "no such file": (robot_file_request(tmp_path / "missing.robot.yaml"), "missing.robot.yaml"),
        "a malformed file": (robot_file_request(malformed), f"{malformed}: legs"),
        "another robot's name": (robot_file_request(robot_file, robot="amber3m"), "disagree"),
    }
    for case, (request, words) in refusals.items():
        answer = call(client_node, "plan_gait", request, wait=30, timeout=60)
        assert not answer.success and answer.message.startswith("invalid request: ") and words in answer.message, (
            case, answer.message)
    assert planner.running
    assert call(client_node, "plan_gait", robot_file_request(robot_file), wait=30, timeout=60).success
