"""Spinning a node until its process is told to stop, the same way in every node's ``main``.

rclpy's SIGINT handler shuts the context down from under a spinning executor. Depending on where the
executor (or a callback) is at that moment, the spin ends in ``KeyboardInterrupt``, in
``ExternalShutdownException``, in an ``RCLError`` ("the given context is not valid" while building
the wait set, "publisher's context is invalid" from a publish in a callback), or in pybind11's plain
``RuntimeError`` from a subscription's take ("Unable to convert call argument '0' to Python object": the
demo's controller, stopped while cmd_vel and its gait topics were arriving, exited 1 with it once in a
CI run). Once the context is down all of them mean "stopped": the node's ``main`` cleans up and exits 0.
Any of them while the context is still valid is a real failure and is raised.
"""

from __future__ import annotations

import rclpy
from rclpy.executors import ExternalShutdownException


def spin_until_shutdown(node, executor=None) -> None:
    """``rclpy.spin(node)`` (or ``executor.spin()``) until SIGINT or shutdown; returns when stopped."""
    try:
        if executor is None:
            rclpy.spin(node)
        else:
            executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        return
    except RuntimeError:            # RCLError is one
        if rclpy.ok(context=node.context):
            raise
