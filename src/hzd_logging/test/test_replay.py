"""Replay over real DDS: recorded timing on a 1 kHz topic, rate factor, topic filter, recorded QoS."""

import subprocess
import sys
import threading
import time

import numpy as np
import pytest
import rclpy
from logging_support import subprocess_env
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import serialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from hzd_logging import bag as bagfmt
from hzd_logging.replay import Player, qos_from_recorded

DOMAIN = 44
PERIOD_NS = 1_000_000


def write_1khz_bag(directory, count: int) -> list[int]:
    """A bag with a 1 kHz best-effort JointState topic (recorded timing with some jitter) and a
    latched String topic."""
    rng = np.random.default_rng(3)
    log_times = (5_000_000_000 + np.arange(count) * PERIOD_NS + rng.integers(-200_000, 200_000, count)).tolist()
    with bagfmt.BagWriter(directory) as writer:
        writer.add_topic("/fast", "sensor_msgs/msg/JointState",
                         offered_qos_profiles=[bagfmt.default_qos_dict(reliability="best_effort")])
        writer.add_topic("/latched", "std_msgs/msg/String",
                         offered_qos_profiles=[bagfmt.default_qos_dict(durability="transient_local")])
        writer.write("/latched", serialize_message(String(data="gait v1")), log_times[0] - 1)
        for i, log_time in enumerate(log_times):
            writer.write("/fast", serialize_message(JointState(name=["i"], position=[float(i)])), log_time)
    return log_times


class Listener:
    def __init__(self, node, topic: str, message_type, qos):
        self.received = []          # (middleware source time ns, message)
        node.create_subscription(message_type, topic, self._on_message, qos)

    def _on_message(self, message, info):
        # the source timestamp is taken by the middleware in the player's publishing thread: the
        # time the message was put on the topic (the listener's own scheduling does not enter)
        self.received.append((info["source_timestamp"], message))


def listen(make_context):
    context = make_context(DOMAIN)
    node = rclpy.create_node("listener", context=context)
    fast = Listener(node, "/fast", JointState, QoSProfile(depth=2000, reliability=ReliabilityPolicy.BEST_EFFORT))
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    thread = threading.Thread(target=executor.spin, daemon=True)
    thread.start()
    return node, fast, executor, thread


def replay_in_subprocess(tmp_path, make_context, *, rate: float, count: int = 1500):
    """The replay CLI in its own process (its timing must not share a GIL with the listener)."""
    directory = tmp_path / "bag"
    log_times = write_1khz_bag(directory, count)
    node, fast, executor, thread = listen(make_context)
    try:
        result = subprocess.run(
            [sys.executable, "-m", "hzd_logging.replay", str(directory), "--rate", str(rate), "--delay", "0.3",
             "--wait-for-subscribers", "20",
             "--topics", "/fast", "--realtime-priority", "10"],     # a loaded machine wakes normal processes late
            env=subprocess_env(DOMAIN), capture_output=True, text=True, timeout=60)
        time.sleep(0.2)                     # the last messages in flight
    finally:
        executor.shutdown()
        thread.join()
    assert result.returncode == 0, result.stdout + result.stderr
    assert f"'published': {count}" in result.stdout
    return log_times, fast


def timing_errors(log_times, received, rate: float) -> np.ndarray:
    """Receive time minus recorded time (scaled by the rate), per message, minus the median offset."""
    indices = [int(message.position[0]) for _, message in received]
    recorded = (np.array(log_times)[indices] - log_times[0]) / rate
    arrived = np.array([stamp for stamp, _ in received], dtype=float)
    errors = (arrived - arrived[0]) - recorded
    return (errors - np.median(errors)) * 1e-9


def test_replay_keeps_recorded_timing_on_a_1khz_topic(tmp_path, make_context):
    log_times, fast = replay_in_subprocess(tmp_path, make_context, rate=1.0)
    assert len(fast.received) >= 0.99 * len(log_times)
    errors = timing_errors(log_times, fast.received, 1.0)
    # Every message within 1 ms of its recorded time relative to the first (p95, for the odd
    # scheduler hiccup on this shared 2-core machine; benchmarks/bench_recorder.py prints the tails),
    # and no drift: absolute deadlines, the last messages are on time too.
    assert np.percentile(np.abs(errors), 95) < 1e-3, f"p95 {np.percentile(np.abs(errors), 95) * 1e3:.3f} ms"
    assert np.median(np.abs(errors)) < 0.2e-3
    assert abs(np.median(errors[-200:])) < 0.5e-3


def test_rate_factor_scales_the_timing(tmp_path, make_context):
    log_times, fast = replay_in_subprocess(tmp_path, make_context, rate=2.0, count=1000)
    arrived = np.array([stamp for stamp, _ in fast.received], dtype=float)
    recorded_span = (log_times[-1] - log_times[0]) * 1e-9
    assert (arrived[-1] - arrived[0]) * 1e-9 == pytest.approx(recorded_span / 2, abs=0.05)
    assert np.percentile(np.abs(timing_errors(log_times, fast.received, 2.0)), 95) < 1e-3


def test_topic_filter_and_recorded_qos(tmp_path, make_context):
    """In process: only /latched is replayed, transient local as recorded, so a late subscriber gets it."""
    directory = tmp_path / "bag"
    write_1khz_bag(directory, 200)
    node, fast, executor, thread = listen(make_context)
    player = Player(directory, rate=4.0, topics=["/latched"], context=node.context)
    try:
        stats = player.play(delay=0.5)
        latched = Listener(node, "/latched", String, QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL))
        wait_until = time.monotonic() + 3.0
        while not latched.received and time.monotonic() < wait_until:
            time.sleep(0.05)
    finally:
        executor.shutdown()
        thread.join()
        player.destroy_node()
    assert set(player.publishers_by_topic) == {"/latched"}
    assert stats.published == 1 and not fast.received
    assert [m.data for _, m in latched.received] == ["gait v1"]
    qos = qos_from_recorded([bagfmt.default_qos_dict(reliability="best_effort", durability="transient_local")])
    assert (qos.reliability, qos.durability) == (ReliabilityPolicy.BEST_EFFORT, DurabilityPolicy.TRANSIENT_LOCAL)


def test_bad_rate_is_refused(tmp_path, make_context):
    write_1khz_bag(tmp_path / "bag", 10)
    with pytest.raises(ValueError):
        Player(tmp_path / "bag", rate=0.0, context=make_context(DOMAIN))


def test_loop_repeats_the_bag_until_shutdown(tmp_path, make_context):
    write_1khz_bag(tmp_path / "bag", 50)
    context = make_context(DOMAIN)
    player = Player(tmp_path / "bag", rate=10.0, loop=True, context=context)
    thread = threading.Thread(target=player.play, daemon=True)
    thread.start()
    deadline = time.monotonic() + 10.0
    while player.stats.loops < 3 and time.monotonic() < deadline:
        time.sleep(0.02)
    rclpy.try_shutdown(context=context)
    thread.join(timeout=5.0)
    assert not thread.is_alive()
    assert player.stats.loops >= 3
    assert player.stats.published >= 3 * 51


def test_clock_carries_the_recorded_time(tmp_path, make_context):
    """--clock: /clock follows the bag's log times (rosgraph_msgs/Clock) at the asked rate of bag time."""
    from rosgraph_msgs.msg import Clock

    directory = tmp_path / "bag"
    log_times = write_1khz_bag(directory, 400)            # 0.4 s of bag time
    node, fast, executor, thread = listen(make_context)
    clock = Listener(node, "/clock", Clock, QoSProfile(depth=100))
    player = Player(directory, rate=2.0, topics=["/fast"], clock_rate=50.0, context=node.context)
    try:
        stats = player.play(delay=0.5)
        time.sleep(0.3)
    finally:
        executor.shutdown()
        thread.join()
        player.destroy_node()
    times = [m.clock.sec * 1_000_000_000 + m.clock.nanosec for _, m in clock.received]
    assert stats.clock_messages == len(times) and 15 <= len(times) <= 22     # 50 Hz of 0.4 s bag time, +1
    assert times == sorted(times) and times[0] == log_times[0]
    assert log_times[0] <= times[-1] <= log_times[-1]
    assert min(np.diff(times)) >= 20_000_000                                  # never faster than 50 Hz
