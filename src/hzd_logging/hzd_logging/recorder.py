"""Recorder node: chosen topics (or all) to an MCAP bag in rosbag2's layout.

    recorder -o runs/walk1 /controller/state /controller/command /diagnostics /gait
    recorder -a -o runs/walk1 --max-bag-size 100000000
    recorder --reindex runs/walk1          # finalise a bag whose recorder was killed

Topics are discovered periodically (``get_topic_names_and_types``); each is subscribed raw (CDR
bytes, no deserialisation) with its publishers' QoS: best effort if any publisher is best effort
(a reliable subscription would receive nothing from it), transient local if every publisher is
(to get latched messages such as /gait). A later publisher that needs weaker QoS makes the recorder
re-subscribe. SIGINT/SIGTERM finalise the bag. After each chunk the file is a complete MCAP file
(a footer without summary at its end), so what a SIGKILL leaves opens in mcap's readers and rosbags
as it is and holds every message older than ``--flush-interval`` + ``--reorder-window`` seconds
(default 0.1 + 0.02 s); ``--reindex`` adds the summary (indexes, statistics) and the message counts.

A write error (disk full, the disk gone read-only) stops the recording cleanly: no traceback, no more
writes, the bag is finalised if the disk lets it (else its complete chunks stay readable and
``--reindex`` finalises it once there is space), and the recorder says how many messages it kept and
exits with status 1.
"""

from __future__ import annotations

import argparse
import dataclasses
import re
import signal
import sys
import threading
import time
from datetime import datetime
from pathlib import Path

import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from rclpy.utilities import remove_ros_args

from hzd_logging import bag as bagfmt
from hzd_logging import msgdefs


@dataclasses.dataclass(frozen=True)
class RecorderOptions:
    output: Path
    topics: tuple[str, ...] = ()
    all_topics: bool = False
    exclude: str = ""                 # regex of topic names not to record
    include_hidden: bool = False
    compression: str = "zstd"
    chunk_size: int = 256 * 1024
    flush_interval: float = 0.1
    reorder_window: float = 0.02      # s of log time held to write messages in time order
    sync: bool = False                # fdatasync each chunk (power loss; a killed process needs none)
    max_bag_size: int = 0             # bytes per file, 0 = no split
    max_bag_duration: float = 0.0     # seconds per file, 0 = no split
    discovery_period: float = 0.1
    queue_depth: int = 1000
    use_message_info: bool = True     # receive/source timestamps from the middleware

    def __post_init__(self):
        if not self.all_topics and not self.topics:
            raise ValueError("give topics to record, or record all of them (-a, all_topics=True)")
        if self.flush_interval <= 0 or self.discovery_period <= 0:
            raise ValueError("flush_interval and discovery_period must be positive")
        if self.reorder_window < 0:
            raise ValueError("reorder_window must be >= 0")


@dataclasses.dataclass
class _Subscribed:
    subscription: object
    reliability: ReliabilityPolicy
    durability: DurabilityPolicy
    publishers: set            # endpoint gids already taken into account
    received: int = 0


def default_bag_name() -> str:
    return datetime.now().strftime("rosbag2_%Y_%m_%d-%H_%M_%S")


def match_publishers_qos(publisher_profiles) -> tuple[ReliabilityPolicy, DurabilityPolicy]:
    """The subscription QoS that receives from every publisher (as rosbag2 adapts it)."""
    reliability = ReliabilityPolicy.RELIABLE
    if any(p.reliability == ReliabilityPolicy.BEST_EFFORT for p in publisher_profiles):
        reliability = ReliabilityPolicy.BEST_EFFORT
    durability = DurabilityPolicy.VOLATILE
    if publisher_profiles and all(p.durability == DurabilityPolicy.TRANSIENT_LOCAL for p in publisher_profiles):
        durability = DurabilityPolicy.TRANSIENT_LOCAL
    return reliability, durability


class Recorder(Node):
    """Subscribes raw to the selected topics and writes every message to a :class:`bag.BagWriter`."""

    def __init__(self, options: RecorderOptions, *, node_name: str = "hzd_recorder", **node_kwargs):
        super().__init__(node_name, **node_kwargs)
        self.options = options
        self._exclude = re.compile(options.exclude) if options.exclude else None
        self._lock = threading.Lock()   # bag writes vs flush/close from another thread
        self.bag = bagfmt.BagWriter(
            options.output, compression=options.compression, chunk_size=options.chunk_size,
            flush_interval=options.flush_interval, reorder_window=options.reorder_window,
            max_file_size=options.max_bag_size, max_file_duration=options.max_bag_duration, sync=options.sync,
        )
        self.subscribed: dict[str, _Subscribed] = {}
        self._unrecordable: set[str] = set()
        self.write_error = ""            # the first OSError from the bag; after it nothing more is written
        self.dropped_after_error = 0
        self.on_write_error = lambda: None   # what to do when the disk fails (main: stop and finalise)
        self.discover()
        self._discovery_timer = self.create_timer(options.discovery_period, self.discover)
        self._flush_timer = self.create_timer(min(0.1, options.flush_interval / 2), self._flush_if_due)
        self.get_logger().info(f"recording to {self.bag.directory} ({options.compression} chunks)")

    # -- discovery
    def _selected(self, topic: str) -> bool:
        if self.options.topics and not self.options.all_topics and topic not in self.options.topics:
            return False
        if not self.options.include_hidden and "/_" in topic:
            return False
        return not (self._exclude and self._exclude.search(topic))

    def discover(self) -> None:
        if self.write_error:
            return
        for topic, types in self.get_topic_names_and_types():
            if topic in self._unrecordable or not self._selected(topic):
                continue
            publishers = self.get_publishers_info_by_topic(topic)
            if not publishers:
                continue          # QoS is matched to publishers: wait for one
            known = self.subscribed.get(topic)
            gids = {bytes(p.endpoint_gid) for p in publishers}
            if known is not None and gids <= known.publishers:
                continue
            if len(types) > 1:
                self.get_logger().warning(f"{topic} has several types {types}; recording {types[0]}")
            self._subscribe(topic, types[0], publishers, gids)

    def _subscribe(self, topic: str, type_name: str, publishers, gids: set) -> None:
        reliability, durability = match_publishers_qos([p.qos_profile for p in publishers])
        known = self.subscribed.get(topic)
        if known is not None:
            known.publishers |= gids
            if (reliability, durability) == (known.reliability, known.durability) or (
                    known.reliability == ReliabilityPolicy.BEST_EFFORT
                    and known.durability == DurabilityPolicy.VOLATILE):
                return        # the existing subscription already receives from the new publishers
            self.get_logger().warning(f"{topic}: a new publisher needs other QoS, re-subscribing")
            self.destroy_subscription(known.subscription)
        try:
            message_type = msgdefs.message_class(type_name)
            with self._lock:
                self.bag.add_topic(
                    topic, type_name,
                    offered_qos_profiles=[bagfmt.qos_to_dict(p.qos_profile) for p in publishers],
                    type_description_hash=msgdefs.type_hash(type_name) or _endpoint_hash(publishers),
                )
        except OSError as error:                 # the disk refused the new topic's metadata
            if not self.write_error:
                self._failed(error)
            return
        except (msgdefs.DefinitionNotFoundError, ValueError, RecursionError) as error:
            self._unrecordable.add(topic)
            self.get_logger().error(f"cannot record {topic} ({type_name}): {error}")
            return
        qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=self.options.queue_depth,
                         reliability=reliability, durability=durability)
        subscription = self.create_subscription(
            message_type, topic, self._callback_for(topic), qos, raw=True)
        received = known.received if known else 0
        self.subscribed[topic] = _Subscribed(subscription, reliability, durability,
                                             gids | (known.publishers if known else set()), received)
        self.get_logger().info(
            f"recording {topic} [{type_name}] {reliability.name.lower()}/{durability.name.lower()}")

    def _callback_for(self, topic: str):
        if self.options.use_message_info:
            def on_message(data: bytes, info: dict) -> None:
                received = info.get("received_timestamp") or time.time_ns()
                self.record(topic, data, received, publish_time=info.get("source_timestamp") or received,
                            sequence=info.get("publication_sequence_number") or 0)
        else:
            def on_message(data: bytes) -> None:
                self.record(topic, data, time.time_ns())
        return on_message

    def record(self, topic: str, data: bytes, log_time: int, **details) -> None:
        """Write one message; on the first write error stop writing and report (never raise)."""
        with self._lock:
            if self.write_error:
                self.dropped_after_error += 1
                return
            try:
                self.bag.write(topic, data, log_time, **details)
            except OSError as error:
                self._failed(error)
                return
            self.subscribed[topic].received += 1

    def _failed(self, error: OSError) -> None:
        self.write_error = f"{type(error).__name__}: {error}"
        self.dropped_after_error += 1
        self.get_logger().error(f"bag write failed ({self.write_error}): stopping the recording")
        self.on_write_error()

    # -- flushing and closing
    def _flush_if_due(self) -> None:
        with self._lock:
            if self.bag.closed or self.write_error:
                return
            try:
                self.bag.maybe_flush()
            except OSError as error:
                self._failed(error)

    def close(self) -> str:
        """Finalise the bag (summary, rosbag2 metadata record, metadata.yaml); '' or why it could not."""
        with self._lock:
            try:
                self.bag.close()
            except OSError as error:
                self.bag.closed = True
                return f"{type(error).__name__}: {error}"
            return ""

    def counts(self) -> dict[str, int]:
        return {topic: entry.received for topic, entry in self.subscribed.items()}


def _endpoint_hash(publishers) -> str:
    for publisher in publishers:
        text = str(getattr(publisher, "topic_type_hash", ""))
        if text.startswith("RIHS01_"):
            return text
    return ""


# --------------------------------------------------------------------------------------- CLI
def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="recorder", description=__doc__.split("\n\n")[0])
    parser.add_argument("topics", nargs="*", help="topics to record")
    parser.add_argument("-a", "--all", action="store_true", help="record every topic (discovered periodically)")
    parser.add_argument("-o", "--output", help="bag directory (default rosbag2_<date>-<time>)")
    parser.add_argument("-x", "--exclude", default="", help="regex of topics not to record")
    parser.add_argument("--include-hidden", action="store_true", help="also record hidden topics (/_...)")
    parser.add_argument("--compression", choices=sorted(bagfmt.COMPRESSIONS), default="zstd",
                        help="chunk compression (default zstd)")
    parser.add_argument("--chunk-size", type=int, default=256 * 1024, help="chunk size in bytes (default 256 KiB)")
    parser.add_argument("--flush-interval", type=float, default=0.1,
                        help="close the chunk at least this often, s: bounds what a SIGKILL loses (default 0.1)")
    parser.add_argument("--reorder-window", type=float, default=0.02,
                        help="s of log time messages are held to be written in time order (default 0.02)")
    parser.add_argument("--fsync", action="store_true",
                        help="fdatasync the file after each chunk, so a power loss loses no more than a kill")
    parser.add_argument("-b", "--max-bag-size", type=int, default=0, help="split files at this size, bytes")
    parser.add_argument("-d", "--max-bag-duration", type=float, default=0.0, help="split files after this long, s")
    parser.add_argument("--discovery-period", type=float, default=0.1, help="topic discovery period, s")
    parser.add_argument("--queue-depth", type=int, default=1000, help="subscription queue depth")
    parser.add_argument("--duration", type=float, default=0.0,
                        help="stop and finalise the bag after this many seconds (default: until SIGINT/SIGTERM)")
    parser.add_argument("--reindex", metavar="BAG", help="finalise the files of a bag whose recorder was killed")
    return parser


def options_from_args(args) -> RecorderOptions:
    return RecorderOptions(
        output=Path(args.output or default_bag_name()), topics=tuple(args.topics), all_topics=args.all,
        exclude=args.exclude, include_hidden=args.include_hidden, compression=args.compression,
        chunk_size=args.chunk_size, flush_interval=args.flush_interval, reorder_window=args.reorder_window,
        sync=args.fsync, max_bag_size=args.max_bag_size,
        max_bag_duration=args.max_bag_duration, discovery_period=args.discovery_period,
        queue_depth=args.queue_depth,
    )


def spin_until_stopped(executor, recorder: Recorder, stop: threading.Event, *, drain_timeout: float = 1.0) -> None:
    """Spin until ``stop`` is set, then take what the middleware still holds for the recorder's
    subscriptions (a loaded machine can be a few hundred ms behind) before the bag is closed."""
    while not stop.is_set() and rclpy.ok(context=recorder.context):
        executor.spin_once(timeout_sec=0.1)
    give_up = time.monotonic() + drain_timeout
    while time.monotonic() < give_up and rclpy.ok(context=recorder.context):
        before = recorder.bag.message_count
        executor.spin_once(timeout_sec=0.02)
        if recorder.bag.message_count == before:
            break


def main(argv=None) -> int:
    argv = list(sys.argv if argv is None else argv)
    args = build_parser().parse_args(remove_ros_args(argv)[1:])
    if args.reindex:
        try:
            metadata = bagfmt.reindex(args.reindex)
        except (OSError, ValueError) as error:
            print(f"recorder --reindex: {error}", file=sys.stderr)
            return 2
        print(f"reindexed {args.reindex}: {metadata['message_count']} messages in {metadata['relative_file_paths']}")
        return 0
    try:
        options = options_from_args(args)
    except ValueError as error:
        print(f"recorder: {error}", file=sys.stderr)
        return 2
    # Our own SIGINT/SIGTERM handling: rclpy's would shut the context down at once and drop the
    # messages still queued for the subscriptions.
    rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)
    stop = threading.Event()
    for stop_signal in (signal.SIGINT, signal.SIGTERM):
        signal.signal(stop_signal, lambda *_: stop.set())
    if args.duration > 0:
        timer = threading.Timer(args.duration, stop.set)
        timer.daemon = True
        timer.start()
    recorder = None
    try:
        recorder = Recorder(options)
        recorder.on_write_error = stop.set
        # Not rclpy.experimental.EventsExecutor: in Jazzy it rejects callbacks that take the message
        # info (the middleware's receive/source timestamps) and did not stop on SIGINT/SIGTERM.
        executor = SingleThreadedExecutor()
        executor.add_node(recorder)
        spin_until_stopped(executor, recorder, stop)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except (FileExistsError, OSError) as error:       # the bag directory: exists, unwritable, no space
        print(f"recorder: {error}", file=sys.stderr)
        return 2
    finally:
        if recorder is not None:
            not_finalised = recorder.close()
            report_kept(recorder, not_finalised)
            recorder.destroy_node()
        rclpy.try_shutdown()
    return 1 if recorder is not None and recorder.write_error else 0


def report_kept(recorder: Recorder, not_finalised: str) -> None:
    total = recorder.bag.message_count
    print(f"recorder: {total} messages in {recorder.bag.directory} "
          f"{dict(sorted(recorder.counts().items()))}", flush=True)
    if recorder.write_error:
        print(f"recorder: stopped on a write error ({recorder.write_error}); kept {total} messages, "
              f"{recorder.dropped_after_error} not written", file=sys.stderr, flush=True)
    if not_finalised:
        print(f"recorder: the bag could not be finalised ({not_finalised}); its complete chunks are readable, "
              f"run `recorder --reindex {recorder.bag.directory}` once there is space", file=sys.stderr, flush=True)


if __name__ == "__main__":
    sys.exit(main())
