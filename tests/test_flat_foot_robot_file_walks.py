"""Your flat-foot robot through the ROS graph: the 3D biped on flat soles whose URDF and robot file this test writes
into a temporary folder (tests/flat_foot_biped.py; no packaged robot) is planned by ``hzd-plan --robot-file``, driven
by controller_node (``robot_file:=``, no ``hardware:=``: the robot file's descriptor names the exoskeleton's
motor-driver protocol) and simulated in MuJoCo by sim_exo (``--robot-file``) from the same robot file. A robot
file sim_exo cannot simulate (a bad one, a planar one) stops it with one line naming the file and the key."""

from __future__ import annotations

import json
import subprocess
import time

import pytest
from flat_foot_biped import NAME, robot_file_data, write_biped
from hzd_bringup.demo import default_realtime_cpu
from support import DEMO_STALE_TIMEOUT, python_module, ros_environment
from walker_robot import write_robot

from hzd_core.gait import Gait
from hzd_core.sim.served import board_priority
from hzd_core.udp import free_udp_port

# The robot file's gains (tests/flat_foot_biped.py: measured there in MuJoCo for this biped): the controller node's
# defaults for its robot, not given as parameters (its own defaults are the planar bipeds').
GAINS = {key: robot_file_data()["controller"][key] for key in ("kp", "kd", "blend_fraction")}
PRIORITY = 50                 # the demo's SCHED_FIFO priority of the control loop
EXIT_TIMEOUT = 120.0          # s: bounds a hang only (a program that refuses its input exits within seconds)


@pytest.fixture(autouse=True)
def cache_dir(tmp_path, monkeypatch):
    """Every program's derived parameter files ($HZD_CACHE_DIR/robots) in this test's folder."""
    monkeypatch.setenv("HZD_CACHE_DIR", str(tmp_path / "hzd_cache"))


def plan(robot_file, output) -> Gait:
    """hzd-plan --robot-file at the quick cold weighting (torque only, the default 11 nodes), as a user runs it."""
    result = subprocess.run(python_module("hzd_planner.cli", "--robot-file", robot_file, "--w1", "1", "--w2", "0",
                                          "-o", output, "-q"),
                            env=ros_environment(), capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stdout + result.stderr
    return Gait.load(output)


def start_walking_robot_file(processes, tmp_path, robot_file, gait_file):
    """controller_node and sim_exo for the robot file's robot on loopback, placed as the demo places them: the
    control process at SCHED_FIFO where allowed, sim_exo one priority below on the same CPU, so that a pause of
    that virtual CPU stops both instead of silencing the bridge alone (held on its stand until the first
    command). (controller, sim); sim_exo writes its summary to ``tmp_path / "sim_exo.json"``."""
    bridge_port, driver_port = free_udp_port(), free_udp_port()
    cpu = default_realtime_cpu()
    parameters = (f"gait_file:={gait_file}", f"robot_file:={robot_file}", f"board_port:={bridge_port}",
                  f"local_port:={driver_port}", f"stale_timeout:={DEMO_STALE_TIMEOUT}", f"control_cpu:={cpu}",
                  f"realtime_priority:={PRIORITY}")
    controller = processes.start("controller", python_module(
        "hzd_controller.node", "--ros-args", *(argument for parameter in parameters for argument in ("-p", parameter))))
    sim = processes.start("sim_exo", python_module(
        "atalante_driver.sim_exo", "--bridge-port", bridge_port, "--driver-port", driver_port,
        "--initial-gait", gait_file, "--hold-until-command", "--robot-file", robot_file,
        "--cpu", cpu, "--realtime-priority", board_priority(PRIORITY), "--summary", tmp_path / "sim_exo.json"))
    return controller, sim


def test_controller_node_drives_the_robot_file_biped_on_sim_exo(processes, tmp_path):
    """Through DDS and the exoskeleton's UDP protocol, the robot file's own robot: controller_node takes its gait at
    configure (the descriptor's plugin, no ``hardware:=``) and walks it, sim_exo simulates it. Not ten steps: this
    VM stops a CPU for ~100 ms at a time, and after such a pause the controller's time phase is ahead of the
    simulation, which skipped the ticks it missed; the strider then falls in most runs (docs/robots.md). Walking
    is shown without the pauses: src/atalante_driver/test/test_sim_exo.py (lockstep) and the MuJoCo tests."""
    robot_file = write_biped(tmp_path / "robot")
    gait = plan(robot_file, tmp_path / "gait.yaml")
    assert gait.robot == NAME and gait.metrics["robot_file"]["file"] == str(robot_file)

    controller, sim = start_walking_robot_file(processes, tmp_path, robot_file, tmp_path / "gait.yaml")
    assert processes.wait_for_log(controller, f"controller defaults from the robot file: {GAINS}", timeout=60), (
        controller.log()[-3000:])
    # activation is said in the log (a /diagnostics mode could already read damping after a host pause)
    assert processes.wait_for_log(controller, "controlling atalante_udp hardware", timeout=120), (
        controller.log()[-3000:], sim.log()[-2000:])       # the descriptor's plugin: hardware:= was not given
    time.sleep(2.0)                            # two seconds of commands
    assert sim.running and controller.running, controller.log()[-3000:] + sim.log()[-2000:]
    assert sim.stop() == 0 and controller.stop() == 0, controller.log()[-3000:] + sim.log()[-2000:]
    summary = json.loads((tmp_path / "sim_exo.json").read_text())
    assert summary["robot"] == NAME                 # MuJoCo simulated the robot file's robot, not the exoskeleton
    assert summary["commands_applied"] > 200, summary      # of about 2000 in the two seconds at 1 kHz


def bad_robot_file(tmp_path):
    """The biped's robot file naming a left knee joint its URDF does not have."""
    data = robot_file_data()
    data["legs"]["left"]["knee"] = "l_kne"
    return write_biped(tmp_path / "bad_robot", data), "no joint 'l_kne'"


def planar_robot_file(tmp_path):
    """A planar point-foot robot file: sim_board's robots, not sim_exo's."""
    return write_robot(tmp_path / "planar"), "family: sim_exo simulates flat-foot 3D robots"


@pytest.mark.parametrize("case", [bad_robot_file, planar_robot_file])
def test_a_robot_file_sim_exo_cannot_simulate_stops_it_with_one_line_naming_it(processes, tmp_path, case):
    path, says = case(tmp_path)
    process = processes.start("sim_exo", python_module("atalante_driver.sim_exo", "--bridge-port", "0",
                                                       "--robot-file", path))
    assert process.popen.wait(timeout=EXIT_TIMEOUT) == 2, process.log()[-3000:]
    [line] = [line for line in process.log().splitlines() if line.startswith("sim_exo: ")]
    assert f"{path}: " in line and says in line, line
    assert "Traceback" not in process.log() and "listening" not in process.log(), process.log()[-3000:]
