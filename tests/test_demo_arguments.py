"""The demo's command line: where it puts the 1 kHz loops, and what it passes on to the controller."""

from __future__ import annotations

import os

import pytest
from hzd_bringup.demo import parse_args, sim_arguments


@pytest.mark.parametrize("robot", ["amber3m", "atalante"])
def test_each_simulator_shares_the_controllers_cpu_one_priority_below(robot, tmp_path):
    cpus = sorted(os.sched_getaffinity(0))
    args = parse_args(["--robot", robot, "--realtime-priority", "50"])
    assert args.realtime_cpu == (cpus[-1] if len(cpus) >= 2 else -1)
    command = [str(item) for item in sim_arguments(args, 25000, 25001, tmp_path / "gait.yaml", tmp_path)]
    assert command[command.index("--cpu") + 1] == str(args.realtime_cpu)
    assert command[command.index("--realtime-priority") + 1] == "49"


def test_amber_walks_at_the_controllers_own_stale_limit_the_exoskeleton_at_its_bridge_watchdog():
    assert parse_args([]).stale_timeout is None            # not passed: the controller's 5 ms default
    assert parse_args(["--robot", "atalante"]).stale_timeout == 0.05


@pytest.mark.parametrize("setting", ["busy_wait", ":=0.1", "busy_wait=0.1"])
def test_a_controller_parameter_without_name_and_value_is_refused(setting, capsys):
    with pytest.raises(SystemExit) as exit_info:
        parse_args(["--controller-param", setting])
    assert exit_info.value.code == 2 and "NAME:=VALUE" in capsys.readouterr().err


def test_controller_parameters_are_passed_on_in_order():
    args = parse_args(["--controller-param", "busy_wait:=0.0001", "--controller-param", "phase_lead:=0"])
    assert args.controller_param == ["busy_wait:=0.0001", "phase_lead:=0"]
