"""The launch files of hzd_bringup: ROS 2's YAML launch format only, and each one starts its processes.

Format: every file is checked against the tags, attributes and substitutions of the ROS 2 YAML launch
format that the stack uses (the list in each file's comment, the same as ``hzd_bringup.launch_files``);
the reader refuses anything else with its place. Run: ``hzd-launch`` starts every process of each file
(with throwaway ports and folders) and they stay up until it is stopped with SIGINT; the demo's own walk
(tests/test_walk_end_to_end.py) starts its processes from the simulation files.
"""

from __future__ import annotations

import re
import signal
import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from hzd_bringup.launch_files import ATTRIBUTES, LaunchFileError, load
from support import REPO, ros_environment, wait_for

from hzd_core.udp import free_udp_port

LAUNCH = REPO / "src" / "hzd_bringup" / "launch"
FILES = sorted(LAUNCH.glob("*.launch.yaml"))
GAIT = REPO / "docs" / "results" / "gaits" / "amber3m_w1_1_w2_1.yaml"
# The ROS 2 YAML launch format's own tags and attributes (launch.frontend, launch_ros: arg, include, node)
ROS2_FORMAT = {
    "arg": {"name", "default", "description"},
    "include": {"file", "arg"},
    "node": {"pkg", "exec", "name", "namespace", "param", "remap", "args", "output", "ros_args", "respawn",
             "respawn_delay", "launch-prefix", "env", "exec_name"},
}
SUBSTITUTIONS = {"var", "env", "find-pkg-share", "dirname", "find-pkg-prefix", "find-exec", "exec-in-pkg",
                 "command", "eval", "anon"}


def test_there_are_launch_files_for_both_simulations_and_the_hardware():
    assert {path.name for path in FILES} >= {"amber_sim.launch.yaml", "exo_sim.launch.yaml", "hardware.launch.yaml"}


@pytest.mark.parametrize("path", FILES, ids=lambda path: path.name)
def test_a_file_uses_only_the_ros2_yaml_launch_format(path):
    text = path.read_text()
    assert "ROS 2 YAML launch format" in text and "tests/test_launch_files.py" in text   # says so in its comment
    document = yaml.safe_load(text)
    assert set(document) == {"launch"}
    for item in document["launch"]:
        (tag, body), = item.items()
        assert tag in ROS2_FORMAT and tag in ATTRIBUTES, tag
        assert set(body) <= ROS2_FORMAT[tag] & ATTRIBUTES[tag], (tag, set(body) - ROS2_FORMAT[tag])
    for name in re.findall(r"\$\(([a-z-]+)", text):
        assert name in SUBSTITUTIONS, name


@pytest.mark.parametrize("entry, complaint", [
    ("- group: {}", "tag 'group'"),
    ("- node: {pkg: hzd_controller, exec: controller_node, respawn: 'true'}", "unknown attributes ['respawn']"),
    ("- node: {pkg: hzd_controller}", "missing ['exec']"),
    ("- node: {pkg: hzd_controller, exec: controller_node, args: '$(command ls)'}", "substitution $(command"),
    ("- node: {pkg: hzd_controller, exec: controller_node, args: '$(var nope)'}", "before its arg"),
    ("- arg: {name: x}", "no default"),
])
def test_the_reader_refuses_what_it_cannot_run_with_the_place(tmp_path, entry, complaint):
    path = tmp_path / "bad.launch.yaml"
    path.write_text(f"launch:\n{entry}\n")
    with pytest.raises(LaunchFileError, match=re.escape(complaint)):
        load(path)


def test_an_unknown_launch_argument_is_refused():
    with pytest.raises(LaunchFileError, match="no argument named"):
        load(LAUNCH / "amber_sim.launch.yaml", {"gait_file": GAIT, "gait_flie": GAIT})


def arguments_for(path: Path, tmp_path: Path) -> list[str]:
    """Throwaway values for every argument the file declares that a run here must not share."""
    values = {"gait_file": GAIT, "bag": tmp_path / "bag", "board_port": free_udp_port(),
              "local_port": free_udp_port(), "bridge_port": free_udp_port(), "board_host": "127.0.0.1"}
    if path.name == "exo_sim.launch.yaml":
        from hzd_core.atalante.gaits import standing_gait

        values["gait_file"] = standing_gait().save(tmp_path / "standing.yaml")
    declared = {item["arg"]["name"] for item in yaml.safe_load(path.read_text())["launch"] if "arg" in item}
    return [f"{name}:={value}" for name, value in values.items() if name in declared]


@pytest.mark.parametrize("path", [p for p in FILES if p.name != "planning_and_logging.launch.yaml"],
                         ids=lambda path: path.name)
def test_hzd_launch_starts_every_process_of_a_file(path, tmp_path):
    arguments = arguments_for(path, tmp_path)
    listed = subprocess.run([sys.executable, "-m", "hzd_bringup.launch_cli", str(path), *arguments, "--list"],
                            env=ros_environment(), capture_output=True, text=True, timeout=60, cwd=tmp_path)
    assert listed.returncode == 0, listed.stderr
    labels = [line.split(":")[0] for line in listed.stdout.splitlines()]
    assert "planner" in labels and "controller" in labels, labels
    logs = tmp_path / "logs"
    launch = subprocess.Popen([sys.executable, "-m", "hzd_bringup.launch_cli", str(path), *arguments,
                               "--log-dir", str(logs)], env=ros_environment(), stdout=subprocess.PIPE,
                              stderr=subprocess.STDOUT, text=True, cwd=tmp_path, start_new_session=True)
    try:
        started = wait_for(lambda: all((logs / f"{label}.log").exists() for label in labels), timeout=60)
        # the planner serves; a simulation's controller walks (the hardware file's waits, unconfigured)
        walks = path.name != "hardware.launch.yaml"
        expected = {"planner": "serving"} | ({"controller": "controlling"} if walks else {})
        ready = wait_for(lambda: all(text in (logs / f"{label}.log").read_text() for label, text in expected.items()),
                         timeout=120)
        assert launch.poll() is None, launch.communicate()[0]
        assert started and ready, {label: (logs / f"{label}.log").read_text()[-1500:] for label in labels}
    finally:
        launch.send_signal(signal.SIGINT)
        output = launch.communicate(timeout=60)[0]
    assert launch.returncode == 0, output
    assert "stopped" in output
