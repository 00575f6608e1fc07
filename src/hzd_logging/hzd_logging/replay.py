"""Replay: publish a bag's messages onto their topics at recorded timing.

    replay runs/walk1                       # all topics, recorded timing
    replay runs/walk1 --rate 0.5 --loop --topics /controller/state /gait

Messages are published as their recorded CDR bytes (no deserialisation) with each topic's recorded
QoS (reliability, durability: /gait stays transient local). Timing uses absolute deadlines from
the start of playback, ``start + (log_time - first_log_time) / rate``: the thread sleeps until
shortly before each deadline and busy-waits the rest, so errors do not accumulate.
"""

from __future__ import annotations

import argparse
import collections
import dataclasses
import gc
import sys
import threading
import time
from collections.abc import Iterable

import numpy as np
import rclpy
from builtin_interfaces.msg import Time
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.utilities import remove_ros_args
from rosgraph_msgs.msg import Clock

from hzd_core.realtime import use_fifo
from hzd_logging import bag as bagfmt
from hzd_logging import msgdefs


@dataclasses.dataclass
class PlaybackStats:
    published: int = 0
    clock_messages: int = 0
    loops: int = 0
    # s, actual publish time - deadline, of the latest messages (bounded: a looping replay runs for hours)
    lateness: collections.deque = dataclasses.field(default_factory=lambda: collections.deque(maxlen=200_000))
    skipped_topics: dict = dataclasses.field(default_factory=dict)

    def summary(self) -> dict:
        late = np.array(self.lateness) * 1e3 if self.lateness else np.zeros(1)
        return {"published": self.published, "loops": self.loops, "clock_messages": self.clock_messages,
                "lateness_p50_ms": float(np.percentile(late, 50)), "lateness_p99_ms": float(np.percentile(late, 99)),
                "lateness_max_ms": float(late.max()), "skipped_topics": dict(self.skipped_topics)}


def qos_from_recorded(profiles: list[dict]) -> QoSProfile:
    """A publisher QoS that matches what the recorded publishers offered."""
    profile = profiles[0] if profiles else bagfmt.default_qos_dict()
    reliability = (ReliabilityPolicy.BEST_EFFORT if profile.get("reliability") == "best_effort"
                   else ReliabilityPolicy.RELIABLE)
    durability = (DurabilityPolicy.TRANSIENT_LOCAL if profile.get("durability") == "transient_local"
                  else DurabilityPolicy.VOLATILE)
    depth = max(int(profile.get("depth") or 0), 10)
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth, reliability=reliability, durability=durability)


class _Prefetch:
    """Runs ``function(argument)`` in a daemon thread; :meth:`result` waits for it."""

    def __init__(self, function, argument):
        self._result = None
        self._thread = threading.Thread(target=self._run, args=(function, argument), daemon=True)
        self._thread.start()

    def _run(self, function, argument):
        self._result = function(argument)

    def result(self):
        self._thread.join()
        return self._result


class Player(Node):
    """Publishes a bag's messages; :meth:`play` runs in the calling thread (no executor needed)."""

    def __init__(self, bag_path, *, rate: float = 1.0, loop: bool = False, topics: Iterable[str] | None = None,
                 busy_wait: float = 0.0005, clock_rate: float = 0.0, node_name: str = "hzd_replay", **node_kwargs):
        if rate <= 0:
            raise ValueError(f"rate must be positive, got {rate}")
        if clock_rate < 0:
            raise ValueError(f"clock_rate must be >= 0 (0: no /clock), got {clock_rate}")
        super().__init__(node_name, **node_kwargs)
        self.bag_path = bag_path
        self.rate = float(rate)
        self.loop = loop
        self.busy_wait = float(busy_wait)
        scans: list[bagfmt.FileScan] = []
        recorded = bagfmt.bag_topics(bag_path, scans=scans)
        self.recovery = bagfmt.recovery_notes(scans)     # what was read of files not finalised
        if not any(scan.message_count for scan in scans):
            raise bagfmt.BagError(f"no messages could be read from {bag_path}"
                                  + "".join(f"; {note}" for note in self.recovery))
        wanted = set(topics) if topics else set(recorded)
        missing = wanted - set(recorded)
        if missing:
            self.get_logger().warning(f"topics not in the bag: {sorted(missing)}")
        self.stats = PlaybackStats()
        # /clock (rosgraph_msgs/Clock) carries the bag's recorded time, as `ros2 bag play --clock` does, so
        # nodes with use_sim_time and tools (Foxglove, PlotJuggler) follow the replay's time
        self._clock_period_ns = int(1e9 / clock_rate) if clock_rate else 0
        self._clock_publisher = self.create_publisher(Clock, "/clock", 10) if clock_rate else None
        self._last_clock_ns: int | None = None
        self.publishers_by_topic = {}
        for name in sorted(wanted & set(recorded)):
            info = recorded[name]
            try:
                message_type = msgdefs.message_class(info.type)
            except (msgdefs.DefinitionNotFoundError, ValueError) as error:
                self.stats.skipped_topics[name] = str(error)
                self.get_logger().error(f"not replaying {name}: {error}")
                continue
            self.publishers_by_topic[name] = self.create_publisher(
                message_type, name, qos_from_recorded(info.offered_qos_profiles))

    def play(self, *, delay: float = 0.0, wait_for_subscribers: float = 0.0,
             record_lateness: bool = True) -> PlaybackStats:
        """Publish until the bag ends (or forever with ``loop``), or until rclpy shuts down.

        ``wait_for_subscribers``: wait up to this long for every topic to have a subscriber;
        ``delay``: then wait this long (for discovery to settle on the subscribers' side too).
        """
        files = bagfmt.bag_files(self.bag_path)
        first = self._load(files[0])        # before the clock starts: parsing chunks takes milliseconds
        give_up = time.monotonic() + wait_for_subscribers
        while (time.monotonic() < give_up and rclpy.ok(context=self.context)
               and not all(p.get_subscription_count() for p in self.publishers_by_topic.values())):
            time.sleep(0.02)
        self._sleep_until(time.monotonic() + delay)
        collecting = gc.isenabled()
        gc.disable()                        # a collection pause would make every message after it late
        try:
            while rclpy.ok(context=self.context):
                self._play_once(files, first, record_lateness)
                self.stats.loops += 1
                if not self.loop:
                    break
        finally:
            if collecting:
                gc.enable()
        return self.stats

    def _load(self, file) -> list[bagfmt.BagMessage]:
        return list(bagfmt.read_messages(file, topics=self.publishers_by_topic))

    def _play_once(self, files, first: list, record_lateness: bool) -> None:
        """Play every file; the next file is parsed in a thread while this one plays (short GIL
        switch interval, so the parsing delays a deadline by well under a millisecond)."""
        first_log_time = start = None
        messages = first
        switch_interval = sys.getswitchinterval()
        try:
            for index in range(len(files)):
                loader = None
                if index + 1 < len(files):
                    sys.setswitchinterval(0.0002)
                    loader = _Prefetch(self._load, files[index + 1])
                for message in messages:
                    if first_log_time is None:
                        # The clock starts once the first message is out: a first publish can take
                        # tens of ms (allocations in the middleware), which must not delay the rest.
                        if not self._publish(message):
                            return
                        first_log_time, start = message.log_time, time.monotonic()
                        continue
                    deadline = start + (message.log_time - first_log_time) * 1e-9 / self.rate
                    if not self._sleep_until(deadline) or not self._publish(message):
                        return
                    if record_lateness:
                        self.stats.lateness.append(time.monotonic() - deadline)
                if loader is not None:
                    messages = loader.result()
        finally:
            sys.setswitchinterval(switch_interval)

    def _publish(self, message: bagfmt.BagMessage) -> bool:
        """Publish the recorded bytes; False if rclpy shut down under us (Ctrl-C while publishing)."""
        try:
            self._tick_clock(message.log_time)
            self.publishers_by_topic[message.topic].publish(message.data)
        except Exception:
            if rclpy.ok(context=self.context):
                raise
            return False
        self.stats.published += 1
        return True

    def _tick_clock(self, log_time: int) -> None:
        """The recorded time on /clock, at most every clock period of bag time (and when the bag loops)."""
        if self._clock_publisher is None:
            return
        if self._last_clock_ns is not None and 0 <= log_time - self._last_clock_ns < self._clock_period_ns:
            return
        self._last_clock_ns = log_time
        self._clock_publisher.publish(Clock(clock=Time(sec=log_time // 1_000_000_000,
                                                       nanosec=log_time % 1_000_000_000)))
        self.stats.clock_messages += 1

    def _sleep_until(self, deadline: float) -> bool:
        """Sleep, then busy-wait the last ``busy_wait`` seconds; False if rclpy shut down meanwhile."""
        while True:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                return True
            if not rclpy.ok(context=self.context):
                return False
            if remaining > self.busy_wait:
                time.sleep(min(remaining - self.busy_wait, 0.05))


def use_realtime_priority(priority: int) -> str:
    """Run the calling thread (the one that publishes) as SCHED_FIFO at ``priority``: on a loaded
    machine a normal process wakes up milliseconds late. Returns '' or why it was not possible."""
    note = use_fifo(priority)
    return "" if note.startswith("SCHED_FIFO") else note


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="replay", description="Publish a bag's messages at recorded timing")
    parser.add_argument("bag", help="bag directory (or .mcap file)")
    parser.add_argument("-r", "--rate", type=float, default=1.0, help="playback rate factor (default 1.0)")
    parser.add_argument("-l", "--loop", action="store_true", help="repeat the bag until interrupted")
    parser.add_argument("--topics", nargs="+", help="replay only these topics")
    parser.add_argument("--clock", nargs="?", type=float, const=100.0, default=0.0, metavar="HZ",
                        help="publish the recorded time on /clock (rosgraph_msgs/Clock) at HZ of bag time "
                             "(default 100 when given), for use_sim_time nodes and Foxglove")
    parser.add_argument("--delay", type=float, default=0.5,
                        help="s to wait after creating publishers, for subscribers to match (default 0.5)")
    parser.add_argument("--wait-for-subscribers", type=float, default=0.0, metavar="TIMEOUT",
                        help="first wait up to TIMEOUT s until every replayed topic has a subscriber")
    parser.add_argument("--busy-wait", type=float, default=0.0005,
                        help="s before each deadline spent busy-waiting instead of sleeping (default 0.0005)")
    parser.add_argument("--realtime-priority", type=int, default=0,
                        help="publish from a SCHED_FIFO thread at this priority (1-99; needs the right to)")
    return parser


def main(argv=None) -> int:
    argv = list(sys.argv if argv is None else argv)
    args = build_parser().parse_args(remove_ros_args(argv)[1:])
    rclpy.init(args=argv)
    player = None
    try:
        player = Player(args.bag, rate=args.rate, loop=args.loop, topics=args.topics, busy_wait=args.busy_wait,
                        clock_rate=args.clock)
        for note in player.recovery:
            print(f"replay: {note}", file=sys.stderr, flush=True)
        if args.realtime_priority:
            refused = use_realtime_priority(args.realtime_priority)
            if refused:
                player.get_logger().warning(f"running without real-time priority: {refused}")
        player.play(delay=args.delay, wait_for_subscribers=args.wait_for_subscribers)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except (OSError, ValueError) as error:        # no bag, not a bag, a broken metadata.yaml
        print(f"replay: {error}", file=sys.stderr)
        return 2
    finally:
        if player is not None:
            print(f"replay: {player.stats.summary()}", flush=True)
            player.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
