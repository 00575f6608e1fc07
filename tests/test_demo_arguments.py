"""The demo's command line: where it puts the 1 kHz loops, and what it passes on to the controller."""

from __future__ import annotations

import os

import pytest
from hzd_bringup.demo import board_cpu, parse_args


def test_the_controller_and_the_amber_board_share_the_last_cpu_the_exoskeleton_sim_keeps_its_own():
    cpus = sorted(os.sched_getaffinity(0))
    amber = parse_args([])
    assert amber.realtime_cpu == (cpus[-1] if len(cpus) >= 2 else -1)
    assert board_cpu(amber) == amber.realtime_cpu
    assert board_cpu(parse_args(["--robot", "atalante"])) == -1
    assert amber.stale_timeout is None                   # AMBER walks at the controller's own 5 ms default
    assert parse_args(["--robot", "atalante"]).stale_timeout == 0.05


@pytest.mark.parametrize("setting", ["busy_wait", ":=0.1", "busy_wait=0.1"])
def test_a_controller_parameter_without_name_and_value_is_refused(setting, capsys):
    with pytest.raises(SystemExit) as exit_info:
        parse_args(["--controller-param", setting])
    assert exit_info.value.code == 2 and "NAME:=VALUE" in capsys.readouterr().err


def test_controller_parameters_are_passed_on_in_order():
    args = parse_args(["--controller-param", "busy_wait:=0.0001", "--controller-param", "phase_lead:=0"])
    assert args.controller_param == ["busy_wait:=0.0001", "phase_lead:=0"]
