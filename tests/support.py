"""Helpers for the system tests: real processes in this test run's own ROS domain."""

from __future__ import annotations

import time
from pathlib import Path

import pytest
from hzd_bringup.processes import ProcessGroup, python_module, ros_environment  # noqa: F401 (re-exported)
from rcl_interfaces.srv import GetParameters
from rclpy.parameter import parameter_value_to_python

from hzd_core.udp import free_udp_port
from hzd_interfaces.srv import PlanGait

REPO = Path(__file__).resolve().parents[1]

# The stale-state limit the system tests run the AMBER demo at. Not the demo's 5 ms default: this VM
# pauses now and then (both CPUs, or one, 10-26 ms at load 2-3 in a noisy hour, when a C reference loop
# at SCHED_FIFO saw the same gaps), and a system test must check that the processes
# walk together, not this host's timing; the 5 ms walk is measured by benchmarks/bench_stack.py.
# 50 ms is the board's own command watchdog and the simulated exoskeleton's limit.
DEMO_STALE_TIMEOUT = "0.05"


def committed_file(path: Path) -> Path:
    """``path``, a file the repository ships (a gait under docs/results, ...): a test that needs one fails
    where it is missing, never skips, since a checkout without it is a broken one."""
    if not path.is_file():
        shown = path.relative_to(REPO) if path.is_relative_to(REPO) else path
        pytest.fail(f"{shown} is committed data and missing from this checkout (git checkout -- {shown})",
                    pytrace=False)
    return path


def wait_for(predicate, timeout: float, interval: float = 0.05) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(interval)
    return predicate()


AMBER_GAIT = REPO / "docs" / "results" / "gaits" / "amber3m_w1_1_w2_1.yaml"


def start_walking_amber(processes, tmp_path: Path, *parameters: str, stale_timeout: str = DEMO_STALE_TIMEOUT,
                        gait: Path = AMBER_GAIT, board_arguments: tuple = ()):
    """controller_node driving the MuJoCo AMBER-3M (amber_driver's sim_board) over UDP on loopback, started as
    the demo starts them; ``parameters`` are more controller ``NAME:=VALUE``, ``board_arguments`` more sim_board
    options (``--robot-file FILE``: another planar biped behind the same board). (controller, board); the board
    writes its summary to ``tmp_path / "sim.json"``."""
    board_port, driver_port = free_udp_port(), free_udp_port()
    controller = processes.start("controller", python_module(
        "hzd_controller.node", "--ros-args", "-p", f"gait_file:={gait}", "-p", f"board_port:={board_port}",
        "-p", f"local_port:={driver_port}", "-p", f"stale_timeout:={stale_timeout}",
        *(argument for parameter in parameters for argument in ("-p", parameter))))
    board = processes.start("sim_board", python_module(
        "amber_driver.sim_board", "--board-port", board_port, "--driver-port", driver_port, "--initial-gait", gait,
        "--summary", tmp_path / "sim.json", *board_arguments))
    return controller, board


EXOSKELETON_GAINS = ("kp:=2000.0", "kd:=45.0")      # the exoskeleton stack's launch file's


def start_exoskeleton_controller(processes, gait: Path, *parameters: str, bridge_port=None, driver_port=None,
                                 stale_timeout: str = DEMO_STALE_TIMEOUT):
    """controller_node for the exoskeleton's bridge on loopback (``bridge_port``; default a free port, nobody
    there), as the exoskeleton stack starts it, at its gains; ``parameters`` are more ``NAME:=VALUE``."""
    return processes.start("controller", python_module(
        "hzd_controller.node", "--ros-args", "-p", f"gait_file:={gait}", "-p", "hardware:=atalante_udp",
        "-p", f"board_port:={bridge_port or free_udp_port()}", "-p", f"local_port:={driver_port or free_udp_port()}",
        "-p", f"stale_timeout:={stale_timeout}",
        *(argument for parameter in (*EXOSKELETON_GAINS, *parameters) for argument in ("-p", parameter))))


def start_walking_atalante(processes, tmp_path: Path, gait: Path, *parameters: str,
                           stale_timeout: str = DEMO_STALE_TIMEOUT, wearer: dict | None = None):
    """controller_node driving the MuJoCo exoskeleton (atalante_driver's sim_exo, held on its stand until the
    first command) over UDP on loopback, as the exoskeleton stack starts them (:func:`start_exoskeleton_controller`).
    ``wearer``: the human inside the simulated exoskeleton (a gait file's ``subject`` mapping); None: empty.
    (controller, exo); sim_exo writes its summary to ``tmp_path / "sim_exo.json"``."""
    bridge_port, driver_port = free_udp_port(), free_udp_port()
    controller = start_exoskeleton_controller(processes, gait, *parameters, bridge_port=bridge_port,
                                              driver_port=driver_port, stale_timeout=stale_timeout)
    subject = () if wearer is None else ("--subject", subject_text(wearer))
    exo = processes.start("sim_exo", python_module(
        "atalante_driver.sim_exo", "--bridge-port", bridge_port, "--driver-port", driver_port, "--initial-gait", gait,
        "--hold-until-command", "--summary", tmp_path / "sim_exo.json", *subject))
    return controller, exo


def subject_text(wearer: dict) -> str:
    """sim_exo's ``--subject HEIGHT,MASS,THIGH,SHANK`` of a wearer mapping, at full precision (the simulated
    wearer is the one the gaits were planned for, not a rounded one)."""
    return ",".join(repr(float(wearer[key])) for key in ("height", "mass", "thigh_length", "shank_length"))


def start_planner(processes, tmp_path: Path, *parameters: str, **environment):
    """planner_node serving /plan_gait, its NLP cache in ``tmp_path``."""
    arguments = ["--ros-args", "-p", f"cache_dir:={tmp_path / 'cache'}"]
    arguments += [item for parameter in parameters for item in ("-p", parameter)]
    planner = processes.start("planner", python_module("hzd_planner.node", *arguments), **environment)
    assert processes.wait_for_log(planner, "serving /plan_gait", timeout=60), planner.log()
    return planner


def robot_file_request(robot_file, **fields) -> PlanGait.Request:
    """A plan_gait request naming a robot file, (1, 1), the time limit only bounding a solve; ``fields`` override."""
    return PlanGait.Request(**{"robot_file": str(robot_file), "w1": 1.0, "w2": 1.0, "time_limit": 300.0, **fields})


def ros_parameter(node, executor, name: str, server: str = "/controller"):
    """``server``'s parameter ``name``, asked through ROS as any client would."""
    client = node.create_client(GetParameters, f"{server}/get_parameters")
    assert client.wait_for_service(timeout_sec=30)
    future = client.call_async(GetParameters.Request(names=[name]))
    executor.spin_until_future_complete(future, timeout_sec=30)
    node.destroy_client(client)
    return parameter_value_to_python(future.result().values[0])
