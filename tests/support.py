"""Helpers for the system tests: real processes in this test run's own ROS domain."""

from __future__ import annotations

import time
from pathlib import Path

import pytest
from hzd_bringup.processes import ProcessGroup, python_module, ros_environment  # noqa: F401 (re-exported)

from hzd_core.udp import free_udp_port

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
                        gait: Path = AMBER_GAIT):
    """controller_node driving the MuJoCo AMBER-3M (amber_driver's sim_board) over UDP on loopback, started as
    the demo starts them; ``parameters`` are more controller ``NAME:=VALUE``. (controller, board); the board
    writes its summary to ``tmp_path / "sim.json"``."""
    board_port, driver_port = free_udp_port(), free_udp_port()
    controller = processes.start("controller", python_module(
        "hzd_controller.node", "--ros-args", "-p", f"gait_file:={gait}", "-p", f"board_port:={board_port}",
        "-p", f"local_port:={driver_port}", "-p", f"stale_timeout:={stale_timeout}",
        *(argument for parameter in parameters for argument in ("-p", parameter))))
    board = processes.start("sim_board", python_module(
        "amber_driver.sim_board", "--board-port", board_port, "--driver-port", driver_port, "--initial-gait", gait,
        "--summary", tmp_path / "sim.json"))
    return controller, board
