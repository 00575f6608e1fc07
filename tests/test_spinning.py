"""spin_until_shutdown: what ends a spin when rclpy's SIGINT handler shuts the context down from under it.

A real node in a real context; the executor is one whose spin does what an executor caught mid-take does
(the context shut down, then the take's error), because that moment cannot be hit on purpose.
"""

from __future__ import annotations

import pytest
import rclpy
from hzd_ros.spinning import spin_until_shutdown
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from support import ros_environment


class InterruptedExecutor:
    """``spin`` shuts the context down (if asked) and raises ``error``, as a take interrupted by SIGINT does."""

    def __init__(self, context, error: Exception, shut_down: bool):
        self.context, self.error, self.shut_down = context, error, shut_down

    def spin(self):
        if self.shut_down:
            rclpy.shutdown(context=self.context)
        raise self.error


@pytest.fixture
def node():
    context = rclpy.context.Context()
    rclpy.init(context=context, domain_id=int(ros_environment()["ROS_DOMAIN_ID"]))
    node = rclpy.create_node("spinning_probe", context=context)
    yield node
    node.destroy_node()
    rclpy.try_shutdown(context=context)


TAKE_ERROR = RuntimeError("Unable to convert call argument '0' to Python object")


@pytest.mark.parametrize("error", [TAKE_ERROR, _rclpy.RCLError("the given context is not valid")],
                         ids=["pybind take", "RCLError"])
def test_an_error_after_the_context_went_down_is_a_stop(node, error):
    spin_until_shutdown(node, InterruptedExecutor(node.context, error, shut_down=True))     # returns


@pytest.mark.parametrize("error", [TAKE_ERROR, _rclpy.RCLError("a real failure")], ids=["pybind take", "RCLError"])
def test_the_same_error_while_the_context_is_valid_is_raised(node, error):
    with pytest.raises(RuntimeError, match=str(error)[:20]):
        spin_until_shutdown(node, InterruptedExecutor(node.context, error, shut_down=False))
