"""foxglove_bridge: the running ROS graph, live in Foxglove, over the Foxglove WebSocket protocol.

The protocol is the ``foxglove-sdk`` package's (the well-kept implementation, from PyPI); this node only
connects the two sides. Every topic it discovers (``--topics`` to choose) is subscribed raw, with QoS
matched to its publishers as the recorder does, and forwarded as recorded CDR bytes on a Foxglove
channel whose schema is the full ``ros2msg`` definition (``hzd_logging.msgdefs``), so Foxglove decodes
``tf``, ``robot_description``, ``joint_states``, ``odom`` and the stack's own messages without a ROS
install. Binds 127.0.0.1:8765 by default: open Foxglove, "Open connection", ``ws://localhost:8765``,
and load ``docs/foxglove_layout.json``.

Foxglove can also steer: its Parameters panel reads and sets every node's parameters (named
``/node:parameter``, e.g. ``/controller:kp``), its Service Call panel calls the graph's services, its
Publish panel publishes on topics (CDR). Each write goes to the ROS graph as any ROS client's would (a
parameter through the node's ``set_parameters`` service, so the node's ranges apply) and is logged with
the client's address. What clients may write is ``foxglove_steering.WritePolicy``'s: on a loopback
address anything, unless an allow-list is given; on any other address only what the allow-lists name
(none: watching only).

    foxglove_bridge [--host 127.0.0.1] [--port 8765] [--topics /tf /controller/state ...]
                    [--allow-parameter /controller:kp ...] [--allow-service /controller/reset ...]
                    [--allow-topic /cmd_vel ...]
"""

from __future__ import annotations

import argparse
import sys
import time

import foxglove
import rclpy
from foxglove.websocket import Capability
from rcl_interfaces.msg import ParameterEvent
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile
from rclpy.serialization import deserialize_message, serialize_message
from rclpy.utilities import remove_ros_args

from hzd_logging import msgdefs
from hzd_logging.foxglove_steering import (
    PeerBook,
    RosCalls,
    WritePolicy,
    service_schema,
    split_parameter_name,
    to_foxglove,
    to_ros,
)
from hzd_logging.recorder import match_publishers_qos

DISCOVERY_PERIOD = 1.0     # s between looks for new topics and services
# served through Foxglove's Parameters panel, or the graph's plumbing rather than anything to steer
HIDDEN_SERVICE_TYPES = ("rcl_interfaces/srv/", "type_description_interfaces/srv/")


class FoxgloveBridge(Node):
    def __init__(self, *, host: str = "127.0.0.1", port: int = 8765, topics=(), policy: WritePolicy | None = None,
                 **node_kwargs):
        super().__init__("foxglove_bridge", **node_kwargs)
        self.wanted = set(topics)
        self.policy = WritePolicy.for_host(host) if policy is None else policy
        self.peers = PeerBook()
        self.peers.attach()
        self.calls = RosCalls(self)
        self.server = foxglove.start_server(
            name="hzd_stack", host=host, port=port, capabilities=self._capabilities(),
            server_listener=Steering(self), supported_encodings=["cdr"])
        self.channels: dict[str, foxglove.Channel] = {}
        self.forwarded: dict[str, int] = {}
        self._unbridgeable: set[str] = set()
        self.served_services: set[str] = set()
        self._unservable: set[str] = set()
        self.watched_parameters: set[str] = set()
        self.create_subscription(ParameterEvent, "/parameter_events", self._on_parameter_event, 100)
        self.discover()
        self.create_timer(DISCOVERY_PERIOD, self.discover)
        self.get_logger().info(f"serving the ROS graph to Foxglove at ws://{host}:{self.server.port}; "
                               f"{self.policy.describe()}")

    def _capabilities(self) -> list[Capability]:
        capabilities = [Capability.Parameters]          # reading is watching; a set is judged per parameter
        if self.policy.calls_services:
            capabilities.append(Capability.Services)
        if self.policy.publishes:
            capabilities.append(Capability.ClientPublish)
        return capabilities

    @property
    def port(self) -> int:
        return self.server.port

    def discover(self) -> None:
        self._discover_topics()
        if self.policy.calls_services:
            self._discover_services()

    def _discover_topics(self) -> None:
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

    def _discover_services(self) -> None:
        own = self.get_fully_qualified_name() + "/"
        for name, types in self.get_service_names_and_types():
            if (name in self.served_services or name in self._unservable or name.startswith(own) or "/_action/" in name
                    or types[0].startswith(HIDDEN_SERVICE_TYPES) or not self.policy.may_call_service(name)
                    or not self.count_services(name)):
                continue
            self._serve(name, types[0])

    def _serve(self, name: str, type_name: str) -> None:
        try:
            service_type = msgdefs.message_class(type_name)
            schema = service_schema(type_name)
        except (msgdefs.DefinitionNotFoundError, ValueError, RecursionError) as error:
            self._unservable.add(name)
            self.get_logger().warning(f"not serving {name} ({type_name}): {error}")
            return

        def handler(request: foxglove.ServiceRequest) -> bytes:
            return serialize_message(self.answer_call(name, service_type, request))

        self.server.add_services([foxglove.Service(name, schema=schema, handler=handler)])
        self.served_services.add(name)
        self.get_logger().info(f"serving service {name} [{type_name}]")

    def answer_call(self, name: str, service_type, request: foxglove.ServiceRequest):
        """A client's call, made by a real rclpy client; an error is the client's answer (and logged)."""
        who = self.peers.name(request.client_id)
        try:
            if request.encoding != "cdr":
                raise ValueError(f"request encoding {request.encoding!r} is not cdr")
            try:
                message = deserialize_message(request.payload, service_type.Request)
            except Exception as error:   # rclpy raises a bare exception for bytes that are not the type
                raise ValueError(f"request is not a {service_type.__name__} request: {error}") from error
            response = self.calls.call(service_type, name, message)
        except (ValueError, TimeoutError) as error:
            self.get_logger().warning(f"{who} called {name}: failed: {error}")
            raise
        self.get_logger().info(f"{who} called {name}: {response}")
        return response

    def read_parameters(self, names: list[str]) -> list[foxglove.Parameter]:
        """Current values of ``/node:parameter`` names; every parameter of every other node when empty."""
        by_node: dict[str, list[str]] = {}
        if names:
            for name in names:
                try:
                    node, parameter = split_parameter_name(name)
                except ValueError as error:
                    self.get_logger().warning(str(error))
                    continue
                by_node.setdefault(node, []).append(parameter)
        else:
            by_node = dict.fromkeys(self._parameter_nodes())
        found = []
        for node, parameters in by_node.items():
            try:
                parameters = self.calls.list_parameters(node) if parameters is None else parameters
                values = self.calls.get_parameters(node, parameters)
            except TimeoutError as error:
                self.get_logger().warning(f"parameters of {node}: {error}")
                continue
            found += [to_foxglove(f"{node}:{p}", v) for p, v in zip(parameters, values, strict=False)]
        return found

    def _parameter_nodes(self) -> list[str]:
        services = {name for name, _ in self.get_service_names_and_types()}
        nodes = [f"{namespace.rstrip('/')}/{name}" for name, namespace in self.get_node_names_and_namespaces()]
        return [node for node in nodes
                if node != self.get_fully_qualified_name() and f"{node}/get_parameters" in services]

    def write_parameters(self, client_id: int, parameters: list[foxglove.Parameter]) -> list[foxglove.Parameter]:
        """Set what the policy allows through each node's own set_parameters; every answer is logged."""
        who = self.peers.name(client_id)
        by_node: dict[str, list[tuple[str, object]]] = {}
        for parameter in parameters:
            try:
                node, name = split_parameter_name(parameter.name)
            except ValueError as error:
                self.get_logger().warning(f"{who}: {error}")
                continue
            if not self.policy.may_set_parameter(parameter.name):
                self.get_logger().warning(f"{who} may not set {parameter.name} (not allowed on this bridge)")
                self.server.publish_status(f"{parameter.name} is not writable from this bridge",
                                           foxglove.StatusLevel.Warning)
                continue
            by_node.setdefault(node, []).append((name, parameter.get_value()))
        for node, wanted in by_node.items():
            self._set_on_node(who, node, wanted)
        return self.read_parameters([parameter.name for parameter in parameters])

    def _set_on_node(self, who: str, node: str, wanted: list[tuple[str, object]]) -> None:
        try:
            current = self.calls.get_parameters(node, [name for name, _ in wanted])
            values = [(name, to_ros(value, kind.type)) for (name, value), kind in zip(wanted, current, strict=True)]
            results = self.calls.set_parameters(node, values)
        except (TimeoutError, TypeError, ValueError) as error:
            self.get_logger().warning(f"{who} set parameters of {node}: failed: {error}")
            return
        for (name, value), result in zip(wanted, results, strict=True):
            if result.successful:
                self.get_logger().info(f"{who} set {node}:{name} = {value!r}")
            else:
                self.get_logger().warning(f"{who} set {node}:{name} = {value!r}: refused by {node}: {result.reason}")

    def _on_parameter_event(self, event: ParameterEvent) -> None:
        changed = [to_foxglove(f"{event.node}:{p.name}", p.value) for p in [*event.new_parameters,
                                                                             *event.changed_parameters]]
        watched = [parameter for parameter in changed if parameter.name in self.watched_parameters]
        if watched:
            self.server.publish_parameter_values(watched)

    def close(self) -> None:
        self.server.stop()


class Steering:
    """foxglove-sdk's server listener: each write a client asks for, routed to the bridge's ROS side."""

    def __init__(self, bridge: FoxgloveBridge):
        self.bridge = bridge
        self.publishers: dict[tuple[int, int], tuple[object, type]] = {}   # (client, channel) -> publisher, type
        self._ros_publishers: dict[tuple[str, type], object] = {}

    def on_subscribe(self, client, channel) -> None:
        self.bridge.peers.address(client.id)          # learn a watcher's address before any writer's

    def on_get_parameters(self, client, param_names: list[str], request_id: str | None = None):
        self.bridge.peers.address(client.id)
        return self.bridge.read_parameters(param_names)

    def on_set_parameters(self, client, parameters, request_id: str | None = None):
        return self.bridge.write_parameters(client.id, parameters)

    def on_parameters_subscribe(self, param_names: list[str]) -> None:
        self.bridge.watched_parameters.update(param_names)

    def on_parameters_unsubscribe(self, param_names: list[str]) -> None:
        self.bridge.watched_parameters.difference_update(param_names)

    def on_client_advertise(self, client, channel) -> None:
        who, log = self.bridge.peers.name(client.id), self.bridge.get_logger()
        if not self.bridge.policy.may_publish(channel.topic):
            log.warning(f"{who} may not publish on {channel.topic} (not allowed on this bridge)")
            return
        if channel.encoding != "cdr":
            log.warning(f"{who} advertised {channel.topic} in {channel.encoding!r}: only cdr is taken")
            return
        try:
            message_type = msgdefs.message_class(channel.schema_name)
        except (msgdefs.DefinitionNotFoundError, ValueError) as error:
            log.warning(f"{who} advertised {channel.topic}: {error}")
            return
        key = (channel.topic, message_type)
        if key not in self._ros_publishers:
            self._ros_publishers[key] = self.bridge.create_publisher(message_type, channel.topic, 10)
        self.publishers[(client.id, channel.id)] = (self._ros_publishers[key], message_type)
        log.info(f"{who} publishes on {channel.topic} [{channel.schema_name}]")

    def on_client_unadvertise(self, client, client_channel_id: int) -> None:
        self.publishers.pop((client.id, client_channel_id), None)

    def on_message_data(self, client, client_channel_id: int, data: bytes) -> None:
        entry = self.publishers.get((client.id, client_channel_id))
        if entry is None:
            return                                     # refused at advertise time (logged there)
        publisher, message_type = entry
        try:
            message = deserialize_message(data, message_type)
        except Exception as error:   # rclpy raises a bare exception for bytes that are not the type
            self.bridge.get_logger().warning(f"{self.bridge.peers.name(client.id)} sent bytes that are not "
                                             f"a {message_type.__name__} on {publisher.topic_name}: {error}")
            return
        publisher.publish(message)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="foxglove_bridge", description=__doc__.split("\n\n")[0])
    parser.add_argument("--host", default="127.0.0.1",
                        help="address to serve on (default 127.0.0.1: this machine only)")
    parser.add_argument("--port", type=int, default=8765, help="WebSocket port (default 8765; 0: any free port)")
    parser.add_argument("--topics", nargs="+", default=(), help="bridge only these topics (default: every topic)")
    allow = parser.add_argument_group(
        "steering", "what Foxglove clients may write: on a loopback --host anything unless one of these is "
        "given; on any other address only what these name (none: watching only)")
    allow.add_argument("--allow-parameter", action="extend", nargs="+", default=[], metavar="/NODE:PARAMETER",
                       help="a parameter clients may set, e.g. /controller:kp")
    allow.add_argument("--allow-service", action="extend", nargs="+", default=[], metavar="SERVICE",
                       help="a service clients may call, e.g. /controller/reset")
    allow.add_argument("--allow-topic", action="extend", nargs="+", default=[], metavar="TOPIC",
                       help="a topic clients may publish on, e.g. /cmd_vel")
    return parser


def policy_from_args(args: argparse.Namespace) -> WritePolicy:
    for name in args.allow_parameter:
        split_parameter_name(name)
    return WritePolicy.for_host(args.host, parameters=args.allow_parameter, services=args.allow_service,
                                topics=args.allow_topic)


def main(argv=None) -> int:
    argv = sys.argv if argv is None else argv
    parser = build_parser()
    args = parser.parse_args(remove_ros_args(argv)[1:])
    try:
        policy = policy_from_args(args)
    except ValueError as error:
        parser.error(str(error))
    rclpy.init(args=argv)
    bridge = None
    try:
        bridge = FoxgloveBridge(host=args.host, port=args.port, topics=args.topics, policy=policy)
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
