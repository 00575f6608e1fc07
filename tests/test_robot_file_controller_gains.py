"""controller_node takes a robot file's ``controller`` section as the defaults of kp, kd and blend_fraction (the
gains the robot's own file gives, as hzd-evaluate does); a ``-p`` still wins, and ``ros2 param get`` tells the
gains it runs with. Each node has a namespace of its own: a node of the test before can linger in the graph."""

from __future__ import annotations

from support import python_module, ros_parameter
from walker_robot import robot_file_data, write_robot

from hzd_controller.parameters import BY_NAME

FILE_SETTINGS = {"kp": 350.0, "kd": 15.0, "blend_fraction": 0.3}


def test_a_robot_files_controller_gains_are_the_nodes_defaults_and_a_parameter_wins(processes, tmp_path, graph):
    data = robot_file_data()
    data["controller"] = dict(FILE_SETTINGS)
    robot_file = write_robot(tmp_path, data)
    controller = processes.start("controller", python_module(
        "hzd_controller.node", "--ros-args", "-p", "gait_file:=unused.yaml", "-p", f"robot_file:={robot_file}",
        "-p", "kd:=12.5", "-p", "autostart:=false", "-r", "__ns:=/with_gains"))
    assert processes.wait_for_log(controller, "controller defaults from the robot file", timeout=60), controller.log()
    node, executor = graph
    values = {name: ros_parameter(node, executor, name, "/with_gains/controller") for name in FILE_SETTINGS}
    assert values == {"kp": 350.0, "kd": 12.5, "blend_fraction": 0.3}, values


def test_a_robot_file_without_gains_leaves_the_nodes_defaults(processes, tmp_path, graph):
    data = robot_file_data()
    del data["controller"]
    robot_file = write_robot(tmp_path, data)
    controller = processes.start("controller", python_module(
        "hzd_controller.node", "--ros-args", "-p", "gait_file:=unused.yaml", "-p", f"robot_file:={robot_file}",
        "-p", "autostart:=false", "-r", "__ns:=/without_gains"))
    node, executor = graph
    values = {name: ros_parameter(node, executor, name, "/without_gains/controller") for name in FILE_SETTINGS}
    assert values == {name: BY_NAME[name].default for name in FILE_SETTINGS}, values
    assert "controller defaults from the robot file" not in controller.log()
