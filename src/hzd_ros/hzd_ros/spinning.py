"""Spinning a node until its process is told to stop, the same way in every node's ``main``.

rclpy's SIGINT handler shuts the context down from under a spinning executor. Depending on where the
executor (or a callback) is at that moment, the spin ends in ``KeyboardInterrupt``, in
``ExternalShutdownException``, or in an ``RCLError`` ("the given context is not valid" while building
the wait set, "publisher's context is invalid" from a publish in a callback). Once the context is down
all of them mean "stopped": the node's ``main`` cleans up and exits 0. An ``RCLError`` while the context
is still valid is a real failure and is raised.
"""

from __future__ import annotations

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy


def spin_until_shutdown(node, executor=None) -> None:
    """``rclpy.spin(node)`` (or ``executor.spin()``) until SIGINT or shutdown; returns when stopped."""
    try:
        if executor is None:
            rclpy.spin(node)
        else:
            executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        return
    except _rclpy.RCLError:
        if rclpy.ok(context=node.context):
            raise
