"""The demo's command line: where it puts the 1 kHz loops, and what it passes on to the controller.

The demo starts its processes from the robot's simulation launch file; these tests read what it would
start (``launch_stack``) without starting anything.
"""

from __future__ import annotations

import os

import pytest
from hzd_bringup.demo import LEAD_IN_STEPS, STEPS_PER_SPEED, SpeedProfile, launch_stack, parse_args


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


def test_amber_walks_its_speed_profile_by_default_the_exoskeleton_its_gait():
    amber = parse_args([]).profile
    assert amber == SpeedProfile((0.35, 0.6, 0.45), STEPS_PER_SPEED)
    assert amber.steps == LEAD_IN_STEPS + 3 * STEPS_PER_SPEED
    assert parse_args(["--robot", "atalante"]).profile is None
    assert parse_args(["--speed-profile", "none"]).profile is None
    ranged = parse_args(["--robot", "atalante", "--speed-profile", "range", "--steps-per-speed", "4"]).profile
    assert ranged.relative and ranged.within(0.2, 0.6) == SpeedProfile((0.3, 0.5, 0.4), 4)
    assert parse_args(["--speed-profile", "0.5,0.7"]).profile == SpeedProfile((0.5, 0.7), STEPS_PER_SPEED)


def test_each_speed_is_commanded_from_its_footstrike_on():
    profile = SpeedProfile((0.5, 0.7), 3, lead_in=2)
    assert [profile.speed_for(count) for count in range(10)] == [None, None, 0.5, 0.5, 0.5, 0.7, 0.7, 0.7, 0.7, 0.7]


@pytest.mark.parametrize("setting", ["0.5,abc", "", "0.5,,0.6", "0.5,-0.1", "nan", "0.5,inf"])
def test_a_bad_speed_profile_is_one_line_of_usage_error(setting, capsys):
    with pytest.raises(SystemExit) as exit_info:
        parse_args(["--speed-profile", setting])
    error = capsys.readouterr().err.splitlines()[-1]
    assert exit_info.value.code == 2 and "--speed-profile takes forward speeds in m/s" in error
    assert error.endswith(repr(setting))


def test_a_speed_held_for_no_footstrike_is_refused(capsys):
    with pytest.raises(SystemExit) as exit_info:
        parse_args(["--steps-per-speed", "0"])
    assert exit_info.value.code == 2 and "--steps-per-speed takes a positive number" in capsys.readouterr().err
