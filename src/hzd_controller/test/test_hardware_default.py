"""The controller's hardware: the plugin ``hardware:=`` names, or the gait's robot's own (its registry descriptor's),
so that no driver package is the controller's default; a robot with none is refused in one line."""

import dataclasses
from types import SimpleNamespace

import pytest

from hzd_controller.hardware_factory import hardware_for
from hzd_controller.parameters import BY_NAME
from hzd_core import robots


def test_empty_means_the_robots_own_plugin():
    assert BY_NAME["hardware"].default == ""
    assert hardware_for("", SimpleNamespace(robot="amber3m")) == robots.robot("amber3m").hardware == "amber_udp"
    assert hardware_for("", SimpleNamespace(robot="atalante")) == "atalante_udp"


def test_a_named_plugin_wins():
    assert hardware_for("steady", SimpleNamespace(robot="atalante")) == "steady"


def test_a_robot_without_a_plugin_is_refused_in_one_line():
    robot = robots.register(dataclasses.replace(robots.robot("rabbit"), name="simulated_only", hardware=""))
    try:
        with pytest.raises(ValueError, match="'simulated_only' has no hardware plugin of its own") as refused:
            hardware_for("", SimpleNamespace(robot=robot.name))
        assert "\n" not in str(refused.value)
    finally:
        robots.unregister(robot.name)
