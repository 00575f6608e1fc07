"""Benchmark of the MCAP recorder (hzd_logging) and of replay timing.

    source ros2_ws/env.sh   # or: AMENT_PREFIX_PATH=.venv PYTHONPATH=src/hzd_logging ...
    python benchmarks/bench_recorder.py                      # 60 s per configuration
    python benchmarks/bench_recorder.py --duration 10 --compressions zstd lz4 none
    python benchmarks/bench_recorder.py --kill-only                     # only the kill -9 loss

For each chunk compression a recorder process (the ``recorder``
CLI) records a synthetic walking run published here at 1 kHz on three JointState topics
(/controller/state, /controller/command, /synthetic/extra_0, best effort) plus /diagnostics at 5 Hz.
Printed per configuration: messages kept vs published on each 1 kHz topic, counted from the first
message the recorder received (discovery) and overall; the recorder's CPU share (user + system time
of its process over the run, in % of one core); bytes per message of the finished file.
Then replay timing: the ``replay`` CLI plays 10 s of the recorded /controller/state (at normal
priority, then SCHED_FIFO 10) and a subscriber here takes, per message, the time it was put on the
topic (middleware source timestamp) and the time it arrived, minus the recorded time (all relative
to the first message).
Then the loss at kill -9: a recorder records the same three 1 kHz topics and is killed with SIGKILL
after ``--kill-after`` s (per ``--flush-intervals``); the file it leaves is opened as it is with
mcap's seeking reader (``make_reader``), mcap's streaming reader (``NonSeekingReader``), rosbags and
``bag.read_messages``. Printed: messages each reader got, the messages published before the kill that
no reader has (per topic, the most of the three) and how many seconds before the kill the last kept
sample of each topic was published.
"""

from __future__ import annotations

import argparse
import bisect
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "src" / "hzd_logging"))
os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
os.environ.setdefault("ROS_DOMAIN_ID", "49")
os.environ["AMENT_PREFIX_PATH"] = os.pathsep.join(
    [str(Path(sys.prefix))] + [p for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p])
os.environ["PYTHONPATH"] = os.pathsep.join(
    [str(REPO / "src" / "hzd_logging")] + [p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p])

import numpy as np  # noqa: E402
import rclpy  # noqa: E402
from machine import describe_machine  # noqa: E402 (benchmarks/machine.py, next to this script)
from mcap.reader import NonSeekingReader, make_reader  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.qos import QoSProfile, ReliabilityPolicy  # noqa: E402
from rclpy.serialization import deserialize_message  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402

from hzd_logging import bag as bagfmt  # noqa: E402
from hzd_logging import synthetic  # noqa: E402

FAST_TOPICS = ("/controller/state", "/controller/command", "/synthetic/extra_0")




def process_cpu_seconds(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")   # utime + stime


def wait_for(condition, timeout: float) -> bool:
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            return False
        time.sleep(0.05)
    return True


def record_once(node, workdir: Path, *, compression: str, duration: float) -> dict:
    directory = workdir / f"bench_{compression}"
    run = synthetic.make_run(duration=duration + 1.0, seed=7)
    publisher = synthetic.SyntheticPublisher(node, run, extra_topics=1)
    recorder = subprocess.Popen(
        [sys.executable, "-m", "hzd_logging.recorder", "-o", str(directory), *FAST_TOPICS, "/diagnostics",
         "--compression", compression],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        if not wait_for(lambda: all(p.get_subscription_count() > 0 for p in
                                    (publisher.state, publisher.command, publisher.extra[0])), 30.0):
            recorder.kill()
            raise RuntimeError(f"the recorder did not subscribe within 30 s: {recorder.communicate()[0]}")
        cpu_before, wall_before = process_cpu_seconds(recorder.pid), time.monotonic()
        publisher.start(duration=duration)
        publisher.wait()
        time.sleep(0.3)
        cpu = process_cpu_seconds(recorder.pid) - cpu_before
        wall = time.monotonic() - wall_before
        recorder.send_signal(signal.SIGINT)
        output, _ = recorder.communicate(timeout=30)
    finally:
        if recorder.poll() is None:
            recorder.kill()
        for entity in (publisher.state, publisher.command, *publisher.extra, publisher.diagnostics):
            node.destroy_publisher(entity)
    if recorder.returncode != 0:
        raise RuntimeError(f"recorder exited with {recorder.returncode}: {output}")

    published = len(publisher.published_stamps)
    index_of = {stamp: i for i, stamp in enumerate(publisher.published_stamps)}
    kept = {topic: [] for topic in FAST_TOPICS}
    message_count = 0
    for message in bagfmt.read_messages(directory):
        message_count += 1
        if message.topic in kept:
            stamp = deserialize_message(message.data, JointState).header.stamp
            kept[message.topic].append(index_of[stamp.sec * 1_000_000_000 + stamp.nanosec])
    size = sum(f.stat().st_size for f in bagfmt.bag_files(directory))
    topics = {}
    for topic, indices in kept.items():
        first = min(indices) if indices else published
        topics[topic] = {"kept": len(indices), "published": published,
                         "after_discovery_pct": 100.0 * len(indices) / max(1, published - first),
                         "overall_pct": 100.0 * len(indices) / max(1, published)}
    return {"compression": compression, "duration_s": duration, "topics": topics,
            "recorder_cpu_pct_of_one_core": 100.0 * cpu / wall, "messages_in_bag": message_count,
            "bytes": size, "bytes_per_message": size / max(1, message_count), "bag": str(directory)}


def kill_once(node, workdir: Path, *, flush_interval: float, kill_after: float, repeat: int = 0) -> dict:
    """Record the three 1 kHz topics, kill the recorder with SIGKILL after ``kill_after`` s, and read
    what it left with every reader, unchanged (no reindex)."""
    directory = workdir / f"killed_{flush_interval:g}_{repeat}"
    run = synthetic.make_run(duration=kill_after + 5.0, seed=7)
    publisher = synthetic.SyntheticPublisher(node, run, extra_topics=1)
    recorder = subprocess.Popen(
        [sys.executable, "-m", "hzd_logging.recorder", "-o", str(directory), *FAST_TOPICS,
         "--flush-interval", str(flush_interval)],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        if not wait_for(lambda: all(p.get_subscription_count() > 0 for p in
                                    (publisher.state, publisher.command, publisher.extra[0])), 30.0):
            raise RuntimeError("the recorder did not subscribe within 30 s")
        time.sleep(1.0)            # the recorder's readers must also have matched
        publisher.start()
        time.sleep(kill_after)
        recorder.send_signal(signal.SIGKILL)
        killed_ns = time.time_ns()
        recorder.wait(timeout=30)
        publisher.stop()
        publisher.wait()
    finally:
        if recorder.poll() is None:
            recorder.kill()
        recorder.communicate()
        for entity in (publisher.state, publisher.command, *publisher.extra, publisher.diagnostics):
            node.destroy_publisher(entity)
    stamps = [stamp for stamp in publisher.published_stamps if stamp <= killed_ns]
    return {"flush_interval_s": flush_interval, "kill_after_s": kill_after,
            "published_before_kill_per_topic": len(stamps), **killed_bag_losses(directory, killed_ns, stamps)}


def killed_bag_losses(directory: Path, killed_ns: int, published_stamps: list[int]) -> dict:
    """What each reader reads of a killed recorder's file, and what was lost at its end: the samples
    published after the last kept one and before the kill (those before the recorder's subscription
    matched are discovery, not the kill)."""
    from rosbags.rosbag2 import Reader

    (file,) = bagfmt.bag_files(directory)
    counts = {}
    with open(file, "rb") as handle:
        counts["mcap_seeking"] = sum(1 for _ in make_reader(handle).iter_messages(log_time_order=False))
    with open(file, "rb") as handle:
        counts["mcap_streaming"] = sum(1 for _ in NonSeekingReader(handle).iter_messages(log_time_order=False))
    with Reader(directory) as reader:
        counts["rosbags"] = sum(1 for _ in reader.messages())
    last_stamp = {topic: 0 for topic in FAST_TOPICS}
    kept = {topic: 0 for topic in FAST_TOPICS}
    for message in bagfmt.read_messages(directory):
        stamp = deserialize_message(message.data, JointState).header.stamp
        last_stamp[message.topic] = max(last_stamp[message.topic], stamp.sec * 1_000_000_000 + stamp.nanosec)
        kept[message.topic] += 1
    counts["bag.read_messages"] = sum(kept.values())
    lost_s = {topic: (killed_ns - stamp) * 1e-9 for topic, stamp in last_stamp.items()}
    lost = {topic: len(published_stamps) - bisect.bisect_right(published_stamps, stamp)
            for topic, stamp in last_stamp.items()}
    return {"read": counts, "kept_per_topic": kept, "lost_at_kill_per_topic": lost,
            "lost_messages_max_per_topic": max(lost.values()),
            "lost_seconds_max": max(lost_s.values()), "file_bytes": file.stat().st_size}


def print_kill(result: dict) -> None:
    print(f"\nkill -9 after {result['kill_after_s']:.0f} s, flush interval {result['flush_interval_s']:g} s "
          f"(3 topics at 1 kHz, {result['published_before_kill_per_topic']} samples each before the kill):")
    print("  read as left: " + ", ".join(f"{reader} {n}" for reader, n in result["read"].items()))
    print(f"  lost: at most {result['lost_messages_max_per_topic']} messages per topic, the last "
          f"{result['lost_seconds_max']:.3f} s before the kill", flush=True)


def trim_bag(source_bag: Path, workdir: Path, seconds: float) -> Path:
    """`seconds` of /controller/state from the recorded bag, as /bench/replayed, with its recorded timing."""
    trimmed = workdir / "replay_source"
    if trimmed.exists():
        return trimmed
    first = None
    with bagfmt.BagWriter(trimmed) as writer:
        writer.add_topic("/bench/replayed", "sensor_msgs/msg/JointState",
                         offered_qos_profiles=[bagfmt.default_qos_dict(reliability="best_effort")])
        for message in bagfmt.read_messages(source_bag, topics=["/controller/state"]):
            first = message.log_time if first is None else first
            if message.log_time - first > seconds * 1e9:
                break
            writer.write("/bench/replayed", message.data, message.log_time)
    return trimmed


def replay_timing(node, trimmed: Path, *, priority: int, seconds: float) -> dict:
    """Replay the trimmed bag with the replay CLI; per message, the time it was put on the topic
    (middleware source timestamp, taken in the player's thread) and the time it arrived here, each
    minus the recorded time, relative to the first message."""
    recorded_by_stamp = {}
    for message in bagfmt.read_messages(trimmed):
        stamp = deserialize_message(message.data, JointState).header.stamp
        recorded_by_stamp[stamp.sec * 1_000_000_000 + stamp.nanosec] = message.log_time
    seen = []

    def on_message(message, info):
        stamp = message.header.stamp
        seen.append((stamp.sec * 1_000_000_000 + stamp.nanosec, info["source_timestamp"], info["received_timestamp"]))

    subscription = node.create_subscription(JointState, "/bench/replayed", on_message,
                                            QoSProfile(depth=5000, reliability=ReliabilityPolicy.BEST_EFFORT))
    command = [sys.executable, "-m", "hzd_logging.replay", str(trimmed), "--delay", "0.3", "--wait-for-subscribers",
               "20", *(["--realtime-priority", str(priority)] if priority else [])]
    result = subprocess.run(command, capture_output=True, text=True, timeout=seconds + 60)
    time.sleep(0.3)
    node.destroy_subscription(subscription)
    if result.returncode != 0 or not seen:
        raise RuntimeError(result.stdout + result.stderr)
    recorded = np.array([recorded_by_stamp[stamp] for stamp, _, _ in seen], dtype=float)

    def errors_ms(times):
        errors = ((times - times[0]) - (recorded - recorded[0])) * 1e-6
        absolute = np.abs(errors - np.median(errors))
        return {"p50": float(np.percentile(absolute, 50)), "p90": float(np.percentile(absolute, 90)),
                "p99": float(np.percentile(absolute, 99)), "max": float(absolute.max()),
                "within_1ms_pct": float(100.0 * np.mean(absolute < 1.0))}

    return {"priority": priority, "messages": len(recorded_by_stamp), "received": len(seen),
            "on_topic": errors_ms(np.array([s for _, s, _ in seen], dtype=float)),
            "arrival": errors_ms(np.array([r for _, _, r in seen], dtype=float)),
            "player": result.stdout.strip().splitlines()[-1] if result.stdout.strip() else ""}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--duration", type=float, default=60.0, help="s of publishing per configuration")
    parser.add_argument("--compressions", nargs="+", default=["zstd", "none"], choices=sorted(bagfmt.COMPRESSIONS),
                        help="chunk compressions to measure (default zstd none)")
    parser.add_argument("--replay-seconds", type=float, default=10.0)
    parser.add_argument("--json", help="also write the results to this file")
    parser.add_argument("--keep", action="store_true", help="keep the bags (printed path)")
    parser.add_argument("--kill-after", type=float, default=5.0, help="s of recording before the kill -9")
    parser.add_argument("--flush-intervals", nargs="+", type=float, default=[0.1, 0.5],
                        help="recorder --flush-interval values for the kill -9 runs (default 0.1 0.5)")
    parser.add_argument("--kill-repeats", type=int, default=3, help="kill -9 runs per flush interval (default 3)")
    parser.add_argument("--kill-only", action="store_true", help="only the kill -9 runs")
    args = parser.parse_args(argv)

    print(describe_machine(), flush=True)
    workdir = Path(tempfile.mkdtemp(prefix="bench_recorder_"))
    rclpy.init()
    node = rclpy.create_node("bench_recorder")
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    spinner = threading.Thread(target=executor.spin, daemon=True)
    spinner.start()
    results = {"machine": describe_machine(), "records": [], "kills": []}
    try:
        for flush_interval in args.flush_intervals:
            for repeat in range(args.kill_repeats):
                results["kills"].append(kill_once(node, workdir, flush_interval=flush_interval,
                                                  kill_after=args.kill_after, repeat=repeat))
                print_kill(results["kills"][-1])
        for compression in [] if args.kill_only else args.compressions:
            result = record_once(node, workdir, compression=compression, duration=args.duration)
            results["records"].append(result)
            print(f"\n{compression} chunks, {args.duration:.0f} s at 1 kHz x 3 topics:")
            for topic, stats in result["topics"].items():
                print(f"  {topic:24s} kept {stats['kept']:6d} of {stats['published']:6d}: "
                      f"{stats['after_discovery_pct']:7.3f} % after discovery, {stats['overall_pct']:7.3f} % overall")
            print(f"  recorder CPU {result['recorder_cpu_pct_of_one_core']:.1f} % of one core; "
                  f"{result['bytes'] / 1e6:.2f} MB, {result['bytes_per_message']:.1f} bytes/message "
                  f"({result['messages_in_bag']} messages)", flush=True)
        results["replay"] = []
        for priority in () if args.kill_only else (0, 10):
            trimmed = trim_bag(Path(results["records"][0]["bag"]), workdir, args.replay_seconds)
            timing = replay_timing(node, trimmed, priority=priority, seconds=args.replay_seconds)
            results["replay"].append(timing)
            print(f"\nreplay of {timing['messages']} messages (1 kHz, {args.replay_seconds:.0f} s), "
                  f"{'SCHED_FIFO ' + str(priority) if priority else 'normal priority'}: received {timing['received']}")
            for what in ("on_topic", "arrival"):
                e = timing[what]
                print(f"  |{what} - recorded| p50 {e['p50']:.3f} ms, p90 {e['p90']:.3f} ms, p99 {e['p99']:.3f} ms, "
                      f"max {e['max']:.3f} ms; {e['within_1ms_pct']:.2f} % within 1 ms")
            print(f"  {timing['player']}", flush=True)
    finally:
        executor.shutdown()
        spinner.join()
        node.destroy_node()
        rclpy.try_shutdown()
        if not args.keep:
            shutil.rmtree(workdir, ignore_errors=True)
        else:
            print(f"bags kept in {workdir}")
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
