"""Operator mistakes at a managed node's command line, caught at start with one line and exit status 2.

A typo in an override or a params-file key (the robot would walk with the default), an override rcl
cannot parse, a params file that is missing or not YAML, a CPU the process may not use, a gait for
another robot: each names the parameter (or file, or robots) and what to do, and no rclpy traceback is
printed. ``--help`` lists the parameters and exits 0 without starting anything.
"""

from __future__ import annotations

import os
import subprocess
import sys

import pytest
from support import REPO, ros_environment

from hzd_core.atalante.gaits import standing_gait

GAIT = REPO / "docs" / "results" / "gaits" / "amber3m_w1_1_w2_1.yaml"
CONTROLLER = ("hzd_controller.node", "-p", f"gait_file:={GAIT}", "-p", "hardware:=steady")
DRIVERS = {"amber_driver": ("amber_driver.node", "board_port"),
           "atalante_driver": ("atalante_driver.node", "bridge_port")}


def run_node(module: str, *ros_arguments: str, timeout: float = 60) -> tuple[int, str]:
    result = subprocess.run([sys.executable, "-m", module, "--ros-args", *map(str, ros_arguments)],
                            env=ros_environment(), capture_output=True, text=True, timeout=timeout, cwd=REPO)
    return result.returncode, result.stdout + result.stderr


def params_file(tmp_path, node: str, body: str):
    path = tmp_path / f"{node}.yaml"
    path.write_text(f"{node}:\n  ros__parameters:\n{body}")
    return path


def refused(code: int, output: str, *expected: str) -> None:
    assert code == 2, output
    assert "Traceback" not in output, output
    for text in expected:
        assert text in output, (text, output)


@pytest.mark.parametrize("typo, meant", [("kpp", "kp"), ("stale_timout", "stale_timeout"), ("gaitfile", "gait_file")])
def test_a_typo_in_an_override_is_refused_with_the_closest_name(typo, meant):
    refused(*run_node(*CONTROLLER, "-p", f"{typo}:=5.0"), f"unknown parameter '{typo}'", f"did you mean '{meant}'")


def test_an_unknown_key_in_a_params_file_is_refused(tmp_path):
    path = params_file(tmp_path, "controller", "    kd: 20.0\n    kp_gain: 300.0\n")
    refused(*run_node(*CONTROLLER, "--params-file", path), "'kp_gain'", "did you mean")


def test_a_params_file_for_another_node_s_parameters_is_refused(tmp_path):
    path = params_file(tmp_path, "/**", "    board_host: 127.0.0.1\n    bridge_port: 26000\n")
    refused(*run_node(*CONTROLLER, "--params-file", path), "'bridge_port'")


@pytest.mark.parametrize("content", ["robot: [unclosed\n", "- a\n- b\n", "\x00\x01binary"])
def test_a_garbage_params_file_is_one_line(tmp_path, content):
    path = tmp_path / "garbage.yaml"
    path.write_text(content)
    refused(*run_node(*CONTROLLER, "--params-file", path), f"params file {path}")


def test_a_missing_params_file_is_named(tmp_path):
    refused(*run_node(*CONTROLLER, "--params-file", tmp_path / "nope.yaml"), "nope.yaml")


@pytest.mark.parametrize("override", ["gait_file:=", "kp:="])
def test_an_override_without_a_value_names_the_parameter(override):
    name = override.split(":=")[0]
    refused(*run_node("hzd_controller.node", "-p", override), f"parameter {name}")


def test_a_cpu_this_process_may_not_use_names_control_cpu():
    cpu = max(os.sched_getaffinity(0)) + 1
    refused(*run_node(*CONTROLLER, "-p", f"control_cpu:={cpu}"), "control_cpu", str(cpu))


def test_a_gait_for_another_robot_names_both(tmp_path):
    gait = standing_gait().save(tmp_path / "exoskeleton.yaml")
    refused(*run_node("hzd_controller.node", "-p", f"gait_file:={gait}", "-p", "hardware:=amber_udp"),
            "'amber_udp'", "'atalante'")


@pytest.mark.parametrize("node", sorted(DRIVERS))
def test_a_driver_refuses_a_typo_and_a_bad_params_file(tmp_path, node):
    module, port = DRIVERS[node]
    refused(*run_node(module, "-p", f"{port[:-1]}:=25000"), "did you mean", f"'{port}'")
    path = params_file(tmp_path, node, "    autostart: false\n    rate_hertz: 500\n")
    refused(*run_node(module, "--params-file", path), "'rate_hertz'", "'rate_hz'")


@pytest.mark.parametrize("module", ["hzd_controller.node", "amber_driver.node", "atalante_driver.node"])
def test_help_lists_the_parameters_and_starts_nothing(module):
    result = subprocess.run([sys.executable, "-m", module, "--help"], env=ros_environment(), capture_output=True,
                            text=True, timeout=60, cwd=REPO)
    assert result.returncode == 0, result.stdout + result.stderr
    assert "parameters:" in result.stdout and "autostart" in result.stdout
    assert "listening" not in result.stdout + result.stderr and "configured" not in result.stdout + result.stderr
