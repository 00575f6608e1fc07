"""Live view: a WebSocket client receives tf and joint states from foxglove_bridge while the demo walks.

The demo (``--foxglove PORT``: planner, recorder, controller, simulated board, and the bridge) walks
AMBER; its controller publishes robot_description, tf and controller/state; foxglove_bridge serves them
on 127.0.0.1 with the Foxglove WebSocket protocol (foxglove-sdk). This test is the Foxglove app: it reads
the channel advertisements, subscribes, and decodes the CDR payloads it receives.
"""

from __future__ import annotations

import json
import socket
import struct
import time

import pytest
from support import DEMO_STALE_TIMEOUT, python_module

websockets_client = pytest.importorskip("websockets.sync.client")
websockets_exceptions = pytest.importorskip("websockets.exceptions")
from rclpy.serialization import deserialize_message  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from tf2_msgs.msg import TFMessage  # noqa: E402

WANTED = {"/tf": TFMessage, "/controller/state": JointState}


def free_tcp_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def connect(port: int, timeout: float):
    deadline = time.monotonic() + timeout
    while True:
        try:
            return websockets_client.connect(f"ws://127.0.0.1:{port}", open_timeout=2,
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
    assert demo.popen.wait(timeout=180) == 0, demo.log()[-3000:]
    assert all(len(messages) >= 20 for messages in received.values()), {t: len(m) for t, m in received.items()}
    by_topic = {channel["topic"]: channel for channel in channels.values()}
    assert by_topic["/tf"]["encoding"] == "cdr" and by_topic["/tf"]["schemaEncoding"] == "ros2msg"
    assert "/robot_description" in by_topic
    frames = {t.child_frame_id for message in received["/tf"] for t in message.transforms}
    assert {"torso", "thigh_right", "shin_left"} <= frames
    assert list(received["/controller/state"][-1].name)[:3] == ["x", "z", "pitch"]
