"""Foxglove live: a WebSocket client watches the demo walk, and steers a walking controller.

The demo (``--foxglove PORT``: planner, recorder, controller, simulated board, and the bridge) walks
AMBER; its controller publishes robot_description, tf and controller/state; foxglove_bridge serves them
on 127.0.0.1 with the Foxglove WebSocket protocol (foxglove-sdk). These tests are the Foxglove app: they
read the channel advertisements, subscribe, and decode the CDR payloads received; set parameters, call
services and publish through the bridge (a controller walking the MuJoCo AMBER over UDP, the bridge on
loopback), and are refused the same writes by a bridge on a non-loopback address of this machine.
"""

from __future__ import annotations

import itertools
import json
import logging
import re
import socket
import struct
import subprocess
import time

import pytest
from rcl_interfaces.srv import SetParameters
from rclpy.parameter import Parameter as RosParameter
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import serialize_message
from std_msgs.msg import String, UInt32
from std_srvs.srv import Trigger
from support import DEMO_STALE_TIMEOUT, REPO, python_module, ros_parameter, start_walking_amber

from hzd_controller.parameters import RUNTIME
from hzd_logging.foxglove_steering import (
    PeerBook,
    WritePolicy,
    is_loopback,
    split_parameter_name,
    to_foxglove,
    to_ros,
)

websockets_client = pytest.importorskip("websockets.sync.client")
websockets_exceptions = pytest.importorskip("websockets.exceptions")
from rclpy.serialization import deserialize_message  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from tf2_msgs.msg import TFMessage  # noqa: E402

WANTED = {"/tf": TFMessage, "/controller/state": JointState}
GAIT = REPO / "docs" / "results" / "gaits" / "amber3m_w1_1_w2_1.yaml"
LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)

STALE_TRIP = "outcome: controller fell back to damping: stale state"   # the demo's summary line


def free_tcp_port(host: str = "127.0.0.1") -> int:
    with socket.socket() as probe:
        probe.bind((host, 0))
        return probe.getsockname()[1]


def connect(port: int, timeout: float, host: str = "127.0.0.1"):
    deadline = time.monotonic() + timeout
    while True:
        try:
            return websockets_client.connect(f"ws://{host}:{port}", open_timeout=2,
                                             subprotocols=["foxglove.sdk.v1", "foxglove.websocket.v1"])
        except OSError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.2)


def test_a_websocket_client_receives_live_tf_and_joint_states_from_the_demo(processes, tmp_path):
    port = free_tcp_port()
    # this tests the bridge, not the 5 ms timing (see support.DEMO_STALE_TIMEOUT)
    demo = processes.start("demo", python_module(
        "hzd_bringup.demo", "--steps", "16", "--out", str(tmp_path / "demo"), "--cache-dir", str(tmp_path / "cache"),
        "--max-walk-time", "40", "--foxglove", str(port), "--stale-timeout", DEMO_STALE_TIMEOUT))
    assert processes.wait_for_log(demo, "starting the controller", 180), demo.log()
    channels, payloads = {}, {topic: [] for topic in WANTED}
    subscriptions = {}                       # subscription id -> channel id
    subscribed_at = {}                       # channel id -> when the newest subscription for it was sent
    ids = iter(range(1, 10**6))

    def subscribe(client, channel_ids):
        """One subscribe op, a fresh subscription id per channel."""
        batch = []
        for channel_id in channel_ids:
            subscription = next(ids)
            subscriptions[subscription], subscribed_at[channel_id] = channel_id, time.monotonic()
            batch.append({"id": subscription, "channelId": channel_id})
        client.send(json.dumps({"op": "subscribe", "subscriptions": batch}))

    with connect(port, 60) as client:
        deadline = time.monotonic() + 90
        while time.monotonic() < deadline and not all(len(v) >= 20 for v in payloads.values()):
            try:
                frame = client.recv(timeout=0.5)
            except TimeoutError:
                frame = None
            except websockets_exceptions.ConnectionClosed:
                break                                              # the demo ended: judge what came
            if isinstance(frame, str):
                message = json.loads(frame)
                for channel in message.get("channels", []) if message.get("op") == "advertise" else []:
                    channels[channel["id"]] = channel
            elif frame is not None and frame[0] == 0x01:           # message data: op, subscription, time, payload
                subscription, _ = struct.unpack_from("<IQ", frame, 1)
                payloads[channels[subscriptions[subscription]]["topic"]].append(bytes(frame[13:]))
            # Subscribe to what is new; again to a channel still silent 2 s after subscribing (foxglove-sdk
            # can take a subscription in the instant a channel is advertised for an unknown channel: CI saw
            # "attempted to subscribe to unknown channel" and no data for that topic while the demo walked).
            silent = [channel_id for channel_id, channel in channels.items() if channel["topic"] in WANTED
                      and (channel_id not in subscribed_at or (not payloads[channel["topic"]]
                                                              and time.monotonic() - subscribed_at[channel_id] > 2))]
            if silent:
                subscribe(client, silent)
    received = {topic: [deserialize_message(data, WANTED[topic]) for data in data_list[-50:]]
                for topic, data_list in payloads.items()}
    # A host stall longer than the stale limit (one CI run saw a 101 ms tick) ends the demo's walk in the damping
    # mode, as it must: that is the controller's timing, which this test does not judge, so that failure alone is
    # let by; the bridge must still have carried what it carried while the robot walked
    code = demo.popen.wait(timeout=180)
    assert code == 0 or (code == 1 and STALE_TRIP in demo.log()), demo.log()[-3000:]
    assert all(len(messages) >= 20 for messages in received.values()), {t: len(m) for t, m in received.items()}
    by_topic = {channel["topic"]: channel for channel in channels.values()}
    assert by_topic["/tf"]["encoding"] == "cdr" and by_topic["/tf"]["schemaEncoding"] == "ros2msg"
    assert "/robot_description" in by_topic
    frames = {t.child_frame_id for message in received["/tf"] for t in message.transforms}
    assert {"base_link", "thigh_right", "shin_left"} <= frames            # REP 105: odom -> base_link -> ...
    assert list(received["/controller/state"][-1].name)[:3] == ["x", "z", "pitch"]


# ------------------------------------------------------------------------------------------- steering

def test_loopback_writes_anything_unless_an_allow_list_narrows_it():
    anything = WritePolicy.for_host("127.0.0.1")
    assert anything.may_set_parameter("/controller:kp") and anything.may_call_service("/controller/reset")
    assert anything.may_publish("/cmd_vel") and is_loopback("localhost") and is_loopback("::1")
    narrowed = WritePolicy.for_host("127.0.0.1", parameters=["/controller:kp"])
    assert narrowed.may_set_parameter("/controller:kp") and not narrowed.may_set_parameter("/controller:kd")
    assert not narrowed.may_call_service("/controller/reset") and not (narrowed.publishes or narrowed.calls_services)


@pytest.mark.parametrize("host", ["0.0.0.0", "192.0.2.2", "::"])
def test_any_other_address_writes_only_what_the_allow_lists_name(host):
    assert not is_loopback(host)
    watching = WritePolicy.for_host(host)
    assert not (watching.may_set_parameter("/controller:kp") or watching.may_call_service("/controller/reset")
                or watching.may_publish("/cmd_vel") or watching.publishes or watching.calls_services)
    allowed = WritePolicy.for_host(host, parameters=["/controller:kp"], services=["/controller/reset"],
                                   topics=["/cmd_vel"])
    assert allowed.may_set_parameter("/controller:kp") and not allowed.may_set_parameter("/planner:kp")
    assert allowed.may_call_service("/controller/reset") and not allowed.may_call_service("/controller/other")
    assert allowed.may_publish("/cmd_vel") and not allowed.may_publish("/tf")


@pytest.mark.parametrize("name", ["controller:kp", "/controller", "/controller:", ""])
def test_a_parameter_name_that_is_not_node_colon_parameter_is_refused_in_one_line(name):
    with pytest.raises(ValueError, match="is not /node:parameter"):
        split_parameter_name(name)


@pytest.mark.parametrize("value", [True, 3, 2.5, "walk", [1, 2], [1.5, 2.0], [True], ["a", "b"], [b"\x01", b"\x02"]])
def test_every_ros_parameter_type_goes_to_foxglove_and_back_unchanged(value):
    ros = RosParameter("p", value=value).get_parameter_value()
    assert to_ros(to_foxglove("/n:p", ros).get_value(), ros.type) == ros


def test_a_whole_number_for_a_double_parameter_stays_a_double():
    double = RosParameter("kp", value=1000.0).get_parameter_value()
    assert to_ros(300, double.type) == RosParameter("kp", value=300.0).get_parameter_value()
    assert to_ros(300, RosParameter("n", value=1).get_parameter_value().type).integer_value == 300


def test_a_client_is_named_by_its_address_once_that_is_certain():
    peers = PeerBook()

    def sdk_logs(message: str) -> None:
        peers._on_record(logging.makeLogRecord({"msg": message}))

    sdk_logs("Registered client 10.0.0.5:4001")
    assert peers.name(1) == "client 1 (10.0.0.5:4001)"
    sdk_logs("Registered client 10.0.0.6:4002")
    sdk_logs("Registered client 10.0.0.7:4003")
    assert peers.address(2) == "one of 10.0.0.6:4002, 10.0.0.7:4003"      # two unnamed: no guess
    sdk_logs("Unregistered client 10.0.0.6:4002")
    assert peers.address(3) == "10.0.0.7:4003" and peers.address(1) == "10.0.0.5:4001"
    sdk_logs("Unregistered client 10.0.0.5:4001")
    assert peers.address(1) == "one of no known address"


def non_loopback_address() -> str | None:
    """This machine's first non-loopback address that a socket binds (traffic to it stays on the machine)."""
    try:
        addresses = subprocess.run(["hostname", "-I"], capture_output=True, text=True, timeout=10).stdout.split()
    except (OSError, subprocess.TimeoutExpired):
        return None
    for address in addresses:
        if ":" in address or is_loopback(address):
            continue
        try:
            free_tcp_port(address)
        except OSError:
            continue
        return address
    return None


class FoxgloveClient:
    """The Foxglove app's side of ws-protocol v1, for what the steering tests send and read."""

    def __init__(self, websocket):
        self.ws = websocket
        self.server_info: dict = {}
        self.services: dict[str, dict] = {}          # name -> advertisement
        self.parameter_values: dict[str, list] = {}  # request id -> parameters
        self.responses: dict[int, bytes | str] = {}  # call id -> CDR payload, or the failure message
        self.ids = itertools.count(1)

    def pump(self, until, timeout: float = 30.0) -> bool:
        """Read frames until ``until()`` holds; False when ``timeout`` (a bound on a hang) passed first."""
        deadline = time.monotonic() + timeout
        while not until():
            if time.monotonic() > deadline:
                return False
            try:
                self._take(self.ws.recv(timeout=0.5))
            except TimeoutError:
                pass
        return True

    def _take(self, frame) -> None:
        if isinstance(frame, str):
            message = json.loads(frame)
            op = message.get("op")
            if op == "serverInfo":
                self.server_info = message
            elif op == "advertiseServices":
                self.services.update({service["name"]: service for service in message["services"]})
            elif op == "parameterValues":
                self.parameter_values[message.get("id", "")] = message["parameters"]
            elif op == "serviceCallFailure":
                self.responses[message["callId"]] = message["message"]
        elif frame[0] == 0x03:                       # service call response: op, service, call, encoding, payload
            _, call_id, encoding_length = struct.unpack_from("<III", frame, 1)
            self.responses[call_id] = bytes(frame[13 + encoding_length:])

    def get_parameter(self, name: str):
        request = f"get-{next(self.ids)}"
        self.ws.send(json.dumps({"op": "getParameters", "id": request, "parameterNames": [name]}))
        assert self.pump(lambda: request in self.parameter_values), f"no parameterValues for {request}"
        return {p["name"]: p.get("value") for p in self.parameter_values[request]}.get(name)

    def wait_for_parameter(self, name: str, timeout: float = 60.0):
        """``name``'s value once the bridge has discovered its node (a bound on a hang, not a race)."""
        deadline = time.monotonic() + timeout
        while (value := self.get_parameter(name)) is None and time.monotonic() < deadline:
            time.sleep(0.2)
        assert value is not None, f"the bridge never found {name}"
        return value

    def set_parameter(self, name: str, value: float) -> dict:
        request = f"set-{next(self.ids)}"
        self.ws.send(json.dumps({"op": "setParameters", "id": request,
                                 "parameters": [{"name": name, "value": value, "type": "float64"}]}))
        assert self.pump(lambda: request in self.parameter_values), f"no parameterValues for {request}"
        return {p["name"]: p.get("value") for p in self.parameter_values[request]}

    def call(self, service_id: int, request) -> bytes | str:
        call_id = next(self.ids)
        self.ws.send(struct.pack("<BIII", 0x02, service_id, call_id, 3) + b"cdr" + serialize_message(request))
        assert self.pump(lambda: call_id in self.responses), f"no answer to call {call_id}"
        return self.responses[call_id]

    def publish(self, channel_id: int, topic: str, message) -> None:
        self.ws.send(json.dumps({"op": "advertise", "channels": [
            {"id": channel_id, "topic": topic, "encoding": "cdr", "schemaName": "std_msgs/msg/String",
             "schemaEncoding": "ros2msg", "schema": "string data"}]}))
        self.ws.send(struct.pack("<BI", 0x01, channel_id) + serialize_message(message))



def set_ros_parameter(node, executor, name: str, value: float) -> None:
    """Set /controller's ``name`` as any ROS client would, not through the bridge."""
    client = node.create_client(SetParameters, "/controller/set_parameters")
    assert client.wait_for_service(timeout_sec=30)
    future = client.call_async(SetParameters.Request(parameters=[RosParameter(name, value=value).to_parameter_msg()]))
    executor.spin_until_future_complete(future, timeout_sec=30)
    node.destroy_client(client)
    assert future.result().results[0].successful, future.result()


def client_address(websocket) -> str:
    """host:port of this end, as the bridge's log names the client."""
    host, port = websocket.local_address[:2]
    return f"{host}:{port}"


def start_bridge(processes, host: str, *allow: str):
    port = free_tcp_port(host)
    bridge = processes.start(f"bridge_{port}", python_module(
        "hzd_logging.foxglove_bridge", "--host", host, "--port", str(port), "--topics", "/controller/step_count",
        *allow))
    assert processes.wait_for_log(bridge, "foxglove_bridge listening", 60), bridge.log()
    return bridge, port


def test_a_websocket_client_tunes_kp_calls_reset_and_publishes_while_the_controller_walks(processes, graph, tmp_path):
    controller, board = start_walking_amber(processes, tmp_path)
    bridge, port = start_bridge(processes, "127.0.0.1")
    node, executor = graph
    steps, heard = [0], []
    node.create_subscription(UInt32, "/controller/step_count", lambda m: steps.__setitem__(0, m.data), LATCHED)
    node.create_subscription(String, "/foxglove_steering_test/said", lambda m: heard.append(m.data), 10)

    def walk_until(count: int, timeout: float = 90.0) -> None:
        for _ in range(int(timeout / 0.05)):
            executor.spin_once(timeout_sec=0.05)
            if steps[0] >= count or not controller.running:
                break
        assert controller.running and board.running, controller.log()[-3000:] + board.log()[-2000:]
        assert steps[0] >= count, (steps[0], controller.log()[-3000:])

    walk_until(2)
    with connect(port, 60) as websocket:
        client = FoxgloveClient(websocket)
        assert client.pump(lambda: "/controller/reset" in client.services), (client.services, bridge.log()[-3000:])
        assert {"parameters", "parametersSubscribe", "services", "clientPublish"} <= set(
            client.server_info["capabilities"])
        address = client_address(websocket)

        # 10 % over the walking default: the controller walks on with it (a larger jump is the gait's risk)
        tuned = round(client.wait_for_parameter("/controller:kp") * 1.1, 6)
        assert client.set_parameter("/controller:kp", tuned)["/controller:kp"] == tuned
        assert ros_parameter(node, executor, "kp") == tuned
        walk_until(steps[0] + 2)
        # the node's own range check answers a bad value, as it would any ROS client's
        assert client.set_parameter("/controller:kp", -5.0)["/controller:kp"] == tuned
        assert ros_parameter(node, executor, "kp") == tuned

        # a change made by another ROS client reaches a client subscribed to that parameter
        websocket.send(json.dumps({"op": "subscribeParameterUpdates", "parameterNames": ["/controller:kd"]}))
        # the server takes a client's messages in order: once this get is answered, the subscription stands
        damped = round(client.get_parameter("/controller:kd") * 1.1, 6)
        set_ros_parameter(node, executor, "kd", damped)
        assert client.pump(lambda: {"name": "/controller:kd", "type": "float64", "value": damped}
                           in client.parameter_values.get("", [])), client.parameter_values

        client.publish(7, "/foxglove_steering_test/said", String(data="hello from foxglove"))
        for _ in range(200):
            executor.spin_once(timeout_sec=0.05)
            if heard:
                break
        assert heard == ["hello from foxglove"], bridge.log()[-3000:]

        # last: a reset restarts the gait from wherever the robot is, which this test does not judge
        assert client.services["/controller/reset"]["type"] == "std_srvs/srv/Trigger"
        answer = client.call(client.services["/controller/reset"]["id"], Trigger.Request())
        assert isinstance(answer, bytes), answer
        reset = deserialize_message(answer, Trigger.Response)
        assert reset.success and reset.message == "was walking", reset
    log = bridge.log()
    assert f"({address}) set /controller:kp = {tuned!r}" in log, log[-3000:]
    assert f"({address}) set /controller:kp = -5.0: refused by /controller" in log, log[-3000:]
    assert f"({address}) called /controller/reset" in log, log[-3000:]
    assert f"({address}) publishes on /foxglove_steering_test/said" in log, log[-3000:]
    assert f"gains changed: {{'kp': {tuned!r}}}" in controller.log(), controller.log()[-3000:]   # the loop has it
    assert controller.running, controller.log()[-3000:]
    assert "Traceback" not in log + controller.log(), (log + controller.log())[-3000:]


def test_a_bridge_on_a_non_loopback_address_refuses_writes_unless_allowed(processes, graph):
    host = non_loopback_address()
    if host is None:
        pytest.skip("this machine has no non-loopback address to bind (the policy is tested above)")
    processes.start("controller", python_module(
        "hzd_controller.node", "--ros-args", "-p", f"gait_file:={GAIT}", "-p", "hardware:=steady",
        "-p", "autostart:=false", "-p", "kp:=1000"))
    node, executor = graph
    watching, watching_port = start_bridge(processes, host)
    with connect(watching_port, 60, host) as websocket:
        client = FoxgloveClient(websocket)
        assert client.pump(lambda: bool(client.server_info))
        capabilities = set(client.server_info["capabilities"])
        assert "parameters" in capabilities and not capabilities & {"services", "clientPublish"}, capabilities
        assert client.wait_for_parameter("/controller:kp") == 1000
        assert client.set_parameter("/controller:kp", 750.0)["/controller:kp"] == 1000.0
        address = client_address(websocket)
    assert ros_parameter(node, executor, "kp") == 1000.0
    assert f"({address}) may not set /controller:kp" in watching.log(), watching.log()[-3000:]

    allowed, allowed_port = start_bridge(processes, host, "--allow-parameter", "/controller:kp")
    with connect(allowed_port, 60, host) as websocket:
        client = FoxgloveClient(websocket)
        assert client.wait_for_parameter("/controller:kp") == 1000
        assert client.set_parameter("/controller:kp", 750.0)["/controller:kp"] == 750.0
        assert client.set_parameter("/controller:kd", 1.0)["/controller:kd"] != 1.0
        address = client_address(websocket)
    assert ros_parameter(node, executor, "kp") == 750.0 and ros_parameter(node, executor, "kd") != 1.0
    assert f"({address}) set /controller:kp = 750.0" in allowed.log(), allowed.log()[-3000:]
    assert f"({address}) may not set /controller:kd" in allowed.log(), allowed.log()[-3000:]


def layout_panels(node) -> list[str]:
    return [node] if isinstance(node, str) else layout_panels(node["first"]) + layout_panels(node["second"])


def test_the_layout_places_every_panel_it_configures_and_its_parameters_panel_names_the_runtime_gains():
    layout = json.loads((REPO / "docs" / "foxglove_layout.json").read_text())
    assert sorted(layout_panels(layout["layout"])) == sorted(layout["configById"])
    title = layout["configById"]["Parameters!gains"]["title"]
    assert set(re.findall(r"/controller:(\w+)", title)) == RUNTIME
