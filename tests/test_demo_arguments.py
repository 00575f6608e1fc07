"""The demo's command line: where it puts the 1 kHz loops, and what it passes on to the controller.

The demo starts its processes from the robot's simulation launch file; these tests read what it would
start (``launch_stack``) without starting anything.
"""

from __future__ import annotations

import os

import pytest
from hzd_bringup.demo import launch_stack, parse_args


def stack(tmp_path, *argv):
    return launch_stack(parse_args(list(argv)), tmp_path, 25000, 25001)


@pytest.mark.parametrize("robot", ["amber3m", "atalante"])
def test_each_simulator_shares_the_controllers_cpu_one_priority_below(robot, tmp_path):
    cpus = sorted(os.sched_getaffinity(0))
    args = parse_args(["--robot", robot, "--realtime-priority", "50"])
    assert args.realtime_cpu == (cpus[-1] if len(cpus) >= 2 else -1)
    processes = launch_stack(args, tmp_path, 25000, 25001)
    command = processes["sim"].argv()
    assert command[command.index("--cpu") + 1] == str(args.realtime_cpu)
    assert command[command.index("--realtime-priority") + 1] == "49"
    assert processes["controller"].parameters["control_cpu"] == str(args.realtime_cpu)
    assert processes["controller"].parameters["realtime_priority"] == "50"
    assert processes["controller"].parameters["gait_file"] == str(tmp_path / "gait.yaml")


def test_amber_walks_at_the_controllers_own_stale_limit_the_exoskeleton_at_its_bridge_watchdog(tmp_path):
    assert "stale_timeout" not in stack(tmp_path)["controller"].parameters      # the controller's 5 ms default
    assert stack(tmp_path, "--robot", "atalante")["controller"].parameters["stale_timeout"] == "0.05"
    assert stack(tmp_path, "--stale-timeout", "0.02")["controller"].parameters["stale_timeout"] == "0.02"


def test_the_gains_are_the_launch_file_s_unless_given(tmp_path):
    exo = stack(tmp_path, "--robot", "atalante")["controller"].parameters
    assert (exo["kp"], exo["kd"]) == ("2000.0", "45.0")
    assert stack(tmp_path, "--robot", "atalante", "--kp", "1500")["controller"].parameters["kp"] == "1500.0"
    assert "kp" not in stack(tmp_path)["controller"].parameters


@pytest.mark.parametrize("setting", ["busy_wait", ":=0.1", "busy_wait=0.1"])
def test_a_controller_parameter_without_name_and_value_is_refused(setting, capsys):
    with pytest.raises(SystemExit) as exit_info:
        parse_args(["--controller-param", setting])
    assert exit_info.value.code == 2 and "NAME:=VALUE" in capsys.readouterr().err


def test_controller_parameters_are_passed_on(tmp_path):
    parameters = stack(tmp_path, "--controller-param", "busy_wait:=0.0001", "--controller-param", "phase_lead:=0")[
        "controller"].parameters
    assert parameters["busy_wait"] == "0.0001" and parameters["phase_lead"] == "0"
