"""What a Foxglove client may write, and the ROS side of each write.

Steering (setting a parameter, calling a service, publishing on a topic) is a privilege. ``WritePolicy``
decides it: a bridge bound to a loopback address only serves this machine, so its clients may write
anything unless the operator gave an allow-list; on any other address it serves watching only, and
clients write exactly what the allow-lists name. Parameters are named ``/node:parameter`` (the
fully-qualified node name, a colon, the parameter name), services and topics by their absolute names.

The ROS side is real: a parameter is set through the owning node's own ``set_parameters`` service (its
ranges and read-only rules apply), a service is called through an rclpy client, a topic is published
through an rclpy publisher of the advertised type after the bytes deserialize as that type.
"""

from __future__ import annotations

import dataclasses
import ipaddress
import logging
import re
import socket
import threading

import foxglove
from ament_index_python.packages import PackageNotFoundError, get_package_share_directory
from rcl_interfaces.msg import ParameterType, ParameterValue
from rcl_interfaces.srv import GetParameters, ListParameters, SetParameters
from rclpy.parameter import Parameter as RosParameter
from rclpy.parameter import parameter_value_to_python

from hzd_logging import msgdefs

SERVICE_TIMEOUT = 3.0      # s a ROS service may take to answer the bridge before the call is reported failed
DISCOVERY_TIMEOUT = 10.0   # s to discover a service first asked for (DDS discovery is slow on a loaded host)


def is_loopback(host: str) -> bool:
    """Whether every address ``host`` names is a loopback address (then only this machine can connect)."""
    try:
        addresses = {info[4][0] for info in socket.getaddrinfo(host, None)}
    except socket.gaierror:
        return False
    return bool(addresses) and all(ipaddress.ip_address(address.split("%")[0]).is_loopback for address in addresses)


@dataclasses.dataclass(frozen=True)
class WritePolicy:
    """What clients may write; ``None`` for a kind means anything of that kind."""

    parameters: frozenset[str] | None = frozenset()
    services: frozenset[str] | None = frozenset()
    topics: frozenset[str] | None = frozenset()

    @classmethod
    def for_host(cls, host: str, *, parameters=(), services=(), topics=()) -> WritePolicy:
        """Anything on loopback without an allow-list; otherwise only what the allow-lists name."""
        if is_loopback(host) and not (parameters or services or topics):
            return cls(parameters=None, services=None, topics=None)
        return cls(frozenset(parameters), frozenset(services), frozenset(topics))

    @staticmethod
    def _allows(allowed: frozenset[str] | None, name: str) -> bool:
        return allowed is None or name in allowed

    def may_set_parameter(self, name: str) -> bool:
        return self._allows(self.parameters, name)

    def may_call_service(self, name: str) -> bool:
        return self._allows(self.services, name)

    def may_publish(self, topic: str) -> bool:
        return self._allows(self.topics, topic)

    @property
    def calls_services(self) -> bool:
        return self.services is None or bool(self.services)

    @property
    def publishes(self) -> bool:
        return self.topics is None or bool(self.topics)

    def describe(self) -> str:
        kinds = {"parameters": self.parameters, "services": self.services, "topics": self.topics}
        parts = [f"{kind} {'any' if allowed is None else (', '.join(sorted(allowed)) or 'none')}"
                 for kind, allowed in kinds.items()]
        return "clients may write " + "; ".join(parts)


def split_parameter_name(name: str) -> tuple[str, str]:
    """``/controller:kp`` -> (``/controller``, ``kp``); a clear ValueError otherwise."""
    node, separator, parameter = name.partition(":")
    if not separator or not node.startswith("/") or not parameter:
        raise ValueError(f"parameter name {name!r} is not /node:parameter")
    return node, parameter


class PeerBook:
    """The network address of each connected client, from the SDK's own connection log.

    foxglove-sdk's Python API names a client by id only, and logs ``Registered client ADDR`` before it
    handles any of that client's messages. So when a client id is first seen and exactly one registered
    address has no id yet, that address is the client's; otherwise the candidates are reported.
    """

    _REGISTERED = re.compile(r"^Registered client (\S+)$")
    _UNREGISTERED = re.compile(r"^Unregistered client (\S+)$")

    def __init__(self):
        self._lock = threading.Lock()
        self._unnamed: list[str] = []
        self._by_id: dict[int, str] = {}

    def attach(self) -> None:
        handler = logging.Handler()
        handler.emit = self._on_record
        logging.getLogger("foxglove.websocket.server").addHandler(handler)
        foxglove.set_log_level("INFO")

    def _on_record(self, record: logging.LogRecord) -> None:
        message = record.getMessage()
        if match := self._REGISTERED.match(message):
            with self._lock:
                self._unnamed.append(match.group(1))
        elif match := self._UNREGISTERED.match(message):
            with self._lock:
                address = match.group(1)
                self._unnamed = [a for a in self._unnamed if a != address]
                self._by_id = {i: a for i, a in self._by_id.items() if a != address}

    def address(self, client_id: int) -> str:
        with self._lock:
            if client_id not in self._by_id and len(self._unnamed) == 1:
                self._by_id[client_id] = self._unnamed.pop()
            if client_id in self._by_id:
                return self._by_id[client_id]
            return "one of " + (", ".join(self._unnamed) or "no known address")

    def name(self, client_id: int) -> str:
        return f"client {client_id} ({self.address(client_id)})"


# ------------------------------------------------------------------------------------------- parameters

def to_foxglove(name: str, value: ParameterValue) -> foxglove.Parameter:
    native = parameter_value_to_python(value)
    hint = {ParameterType.PARAMETER_DOUBLE: foxglove.ParameterType.Float64,
            ParameterType.PARAMETER_DOUBLE_ARRAY: foxglove.ParameterType.Float64Array,
            ParameterType.PARAMETER_BYTE_ARRAY: foxglove.ParameterType.ByteArray}.get(value.type)
    if value.type == ParameterType.PARAMETER_NOT_SET:
        return foxglove.Parameter(name)
    if value.type == ParameterType.PARAMETER_BYTE_ARRAY:
        native = bytes(b[0] if isinstance(b, bytes) else b for b in native)
    return foxglove.Parameter(name, value=list(native) if isinstance(native, tuple) else native, type=hint)


def to_ros(value, current_type: int) -> ParameterValue:
    """A client's value as a ROS parameter value; a whole number for a double parameter stays a double
    (a Foxglove panel may send ``300`` for ``300.0``), anything else is sent as given for the node to judge."""
    if current_type == ParameterType.PARAMETER_DOUBLE and isinstance(value, int) and not isinstance(value, bool):
        value = float(value)
    elif current_type == ParameterType.PARAMETER_DOUBLE_ARRAY and isinstance(value, list):
        value = [float(v) if isinstance(v, int) and not isinstance(v, bool) else v for v in value]
    elif isinstance(value, bytes):                   # rclpy's byte array is a list of one-byte bytes
        value = [bytes([b]) for b in value]
    return RosParameter("value", value=value).get_parameter_value()


class RosCalls:
    """Blocking calls of ROS services from foxglove-sdk's threads, while the node spins elsewhere."""

    def __init__(self, node):
        self.node = node
        self._clients: dict[tuple[str, type], object] = {}
        self._lock = threading.Lock()

    def call(self, service_type, name: str, request, timeout: float = SERVICE_TIMEOUT):
        with self._lock:
            client = self._clients.get((name, service_type))
            if client is None:
                client = self._clients[(name, service_type)] = self.node.create_client(service_type, name)
        if not client.wait_for_service(timeout_sec=DISCOVERY_TIMEOUT):
            raise TimeoutError(f"no {name} service")
        done = threading.Event()
        future = client.call_async(request)
        future.add_done_callback(lambda _: done.set())
        if not done.wait(timeout):
            future.cancel()
            raise TimeoutError(f"{name} did not answer in {timeout:g} s")
        return future.result()

    def list_parameters(self, node: str) -> list[str]:
        return list(self.call(ListParameters, f"{node}/list_parameters", ListParameters.Request()).result.names)

    def get_parameters(self, node: str, names: list[str]) -> list[ParameterValue]:
        return list(self.call(GetParameters, f"{node}/get_parameters", GetParameters.Request(names=names)).values)

    def set_parameters(self, node: str, parameters) -> list:
        """``parameters``: [(name, ParameterValue)]; the node's SetParametersResult for each."""
        request = SetParameters.Request(parameters=[RosParameter(name).to_parameter_msg() for name, _ in parameters])
        for message, (_, value) in zip(request.parameters, parameters, strict=True):
            message.value = value
        return list(self.call(SetParameters, f"{node}/set_parameters", request).results)


# --------------------------------------------------------------------------------------------- services

def _srv_parts(service_type: str) -> tuple[str, str]:
    package, _, name = msgdefs.split_type_name(service_type)
    try:
        path = f"{get_package_share_directory(package)}/srv/{name}.srv"
        with open(path) as stream:
            text = stream.read()
    except (PackageNotFoundError, OSError) as error:
        raise msgdefs.DefinitionNotFoundError(f"no .srv definition of {service_type!r}: {error}") from error
    parts = re.split(r"^---[ \t]*$", text, maxsplit=1, flags=re.MULTILINE)
    if len(parts) != 2:
        raise msgdefs.DefinitionNotFoundError(f"{path} has no '---' between request and response")
    return parts[0], parts[1]


def _full_text(text: str, package: str) -> str:
    for dependency in sorted(msgdefs.field_dependencies(text, package)):
        text += "\n" + msgdefs.DELIMITER + f"MSG: {dependency}\n" + msgdefs.full_definition_text(dependency)
    return text


def service_schema(service_type: str) -> foxglove.ServiceSchema:
    """The ``ros2msg`` schemas of a service's request and response, CDR-encoded on the wire."""
    canonical = msgdefs.canonical_type_name(service_type)
    package = msgdefs.split_type_name(service_type)[0]
    request, response = _srv_parts(service_type)

    def schema(part: str, text: str) -> foxglove.MessageSchema:
        return foxglove.MessageSchema(encoding="cdr", schema=foxglove.Schema(
            name=f"{canonical}_{part}", encoding="ros2msg", data=_full_text(text, package).encode()))

    return foxglove.ServiceSchema(canonical, request=schema("Request", request), response=schema("Response", response))
