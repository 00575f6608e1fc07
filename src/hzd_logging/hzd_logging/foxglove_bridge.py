"""foxglove_bridge: the running ROS graph, live in Foxglove, over the Foxglove WebSocket protocol.

The protocol is the ``foxglove-sdk`` package's (the well-kept implementation, from PyPI); this node only
connects the two sides. Every topic it discovers (``--topics`` to choose) is subscribed raw, with QoS
matched to its publishers as the recorder does, and forwarded as recorded CDR bytes on a Foxglove
channel whose schema is the full ``ros2msg`` definition (``hzd_logging.msgdefs``), so Foxglove decodes
``tf``, ``robot_description``, ``joint_states``, ``odom`` and the stack's own messages without a ROS
install. Binds 127.0.0.1:8765 by default: open Foxglove, "Open connection", ``ws://localhost:8765``,
and load ``docs/foxglove_layout.json``.

    foxglove_bridge [--host 127.0.0.1] [--port 8765] [--topics /tf /controller/state ...]
"""

from __future__ import annotations

import argparse
import sys
import time

import foxglove
import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile
from rclpy.utilities import remove_ros_args

from hzd_logging import msgdefs
from hzd_logging.recorder import match_publishers_qos

DISCOVERY_PERIOD = 1.0     # s between looks for new topics


class FoxgloveBridge(Node):
    def __init__(self, *, host: str = "127.0.0.1", port: int = 8765, topics=(), **node_kwargs):
        super().__init__("foxglove_bridge", **node_kwargs)
        self.wanted = set(topics)
        self.server = foxglove.start_server(name="hzd_stack", host=host, port=port)
        self.channels: dict[str, foxglove.Channel] = {}
        self.forwarded: dict[str, int] = {}
        self._unbridgeable: set[str] = set()
        self.discover()
        self.create_timer(DISCOVERY_PERIOD, self.discover)
        self.get_logger().info(f"serving the ROS graph to Foxglove at ws://{host}:{self.server.port}")

    @property
    def port(self) -> int:
        return self.server.port

    def discover(self) -> None:
        for topic, types in self.get_topic_names_and_types():
            if topic in self.channels or topic in self._unbridgeable or (self.wanted and topic not in self.wanted):
                continue
            publishers = self.get_publishers_info_by_topic(topic)
            if publishers:                   # QoS is matched to the publishers: wait for one
                self._bridge(topic, types[0], publishers)

    def _bridge(self, topic: str, type_name: str, publishers) -> None:
        try:
            message_type = msgdefs.message_class(type_name)
            definition = msgdefs.full_definition_text(type_name)
        except (msgdefs.DefinitionNotFoundError, ValueError, RecursionError) as error:
            self._unbridgeable.add(topic)
            self.get_logger().warning(f"not bridging {topic} ({type_name}): {error}")
            return
        schema = foxglove.Schema(name=msgdefs.canonical_type_name(type_name), encoding="ros2msg",
                                 data=definition.encode())
        channel = foxglove.Channel(topic, schema=schema, message_encoding="cdr")
        reliability, durability = match_publishers_qos([p.qos_profile for p in publishers])
        qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100, reliability=reliability, durability=durability)
        self.channels[topic] = channel
        self.forwarded[topic] = 0

        def forward(data: bytes) -> None:
            channel.log(data, log_time=time.time_ns())
            self.forwarded[topic] += 1

        self.create_subscription(message_type, topic, forward, qos, raw=True)
        self.get_logger().info(f"bridging {topic} [{type_name}]")

    def close(self) -> None:
        self.server.stop()


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="foxglove_bridge", description=__doc__.split("\n\n")[0])
    parser.add_argument("--host", default="127.0.0.1",
                        help="address to serve on (default 127.0.0.1: this machine only)")
    parser.add_argument("--port", type=int, default=8765, help="WebSocket port (default 8765; 0: any free port)")
    parser.add_argument("--topics", nargs="+", default=(), help="bridge only these topics (default: every topic)")
    return parser


def main(argv=None) -> int:
    argv = sys.argv if argv is None else argv
    args = build_parser().parse_args(remove_ros_args(argv)[1:])
    rclpy.init(args=argv)
    bridge = None
    try:
        bridge = FoxgloveBridge(host=args.host, port=args.port, topics=args.topics)
        print(f"foxglove_bridge listening on ws://{args.host}:{bridge.port}", flush=True)
        rclpy.spin(bridge)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if bridge is not None:
            bridge.close()
            bridge.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
