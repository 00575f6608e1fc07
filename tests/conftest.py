"""Fixtures for the system tests."""

import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from support import ProcessGroup, ros_environment


@pytest.fixture
def processes(tmp_path):
    """Processes started by a test, all stopped at its end (SIGINT, then SIGKILL)."""
    group = ProcessGroup(tmp_path / "logs")
    yield group
    group.stop_all()


@pytest.fixture
def graph():
    """A probe node of this test's own in this run's ROS domain, with its executor: (node, executor)."""
    context = rclpy.context.Context()
    rclpy.init(context=context, domain_id=int(ros_environment()["ROS_DOMAIN_ID"]))
    node = rclpy.create_node("test_probe", context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    yield node, executor
    executor.remove_node(node)
    node.destroy_node()
    rclpy.shutdown(context=context)
