"""Bags that survive a crash in every reader, and bags that cannot be read refused in one line.

* a recorder process killed with SIGKILL while it records two 1 kHz topics (real publishers over
  DDS) leaves a file that mcap's seeking and streaming readers and rosbags open as it is, each reading
  every message up to the last chunk, in time order;
* a real recorded bag cut at any offset (hypothesis) is read by ``replay`` and ``hzd-analyze`` up to
  its last complete chunk: they say how many messages they recovered (the count the file's own chunk
  index gives) and never end in a traceback;
* random bytes for a ``.mcap`` file and a broken ``metadata.yaml`` are refused by ``replay``,
  ``hzd-analyze`` (and ``recorder --reindex`` for the bytes) with one line and a non-zero exit.
"""

from __future__ import annotations

import shutil
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
import rclpy
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from logging_support import rosbags_decode, rosbags_typestore_from_bag, standard_reader_counts, subprocess_env
from mcap.reader import make_reader
from mcap.stream_reader import StreamReader, breakup_chunk
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState
from test_recorder import spin_in_thread, wait_for

from hzd_logging import analysis, replay, synthetic
from hzd_logging import bag as bagfmt
from hzd_logging.recorder import Recorder, RecorderOptions

DOMAIN = 13
PROBES = ("/probe", "/probe_b")


def publish_probes(context, *, seconds: float, kill) -> list[int]:
    """Publish JointStates (position[0] = counter) on both probe topics at 1 kHz once the recorder
    subscribed, then call ``kill`` while still publishing; the publish time of each counter."""
    node = rclpy.create_node("probes", context=context)
    best_effort = QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT)
    publishers = [node.create_publisher(JointState, topic, best_effort) for topic in PROBES]
    wait_for(lambda: all(p.get_subscription_count() > 0 for p in publishers), 30.0, "the recorder to subscribe")
    time.sleep(1.0)      # the recorder's readers must also have matched these writers
    published_at, start, i = [], time.monotonic(), 0
    while time.monotonic() - start < seconds:
        delay = start + i * 0.001 - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        for publisher in publishers:
            publisher.publish(JointState(name=["i"], position=[float(i)]))
        published_at.append(time.time_ns())
        i += 1
    kill()
    node.destroy_node()
    return published_at


def test_kill_9_leaves_a_file_every_standard_reader_reads_up_to_its_last_chunk(tmp_path, make_context):
    from rosbags.rosbag2 import Reader

    context = make_context(DOMAIN)
    directory = tmp_path / "killed"
    process = subprocess.Popen(
        [sys.executable, "-m", "hzd_logging.recorder", "-o", str(directory), *PROBES],
        env=subprocess_env(DOMAIN, FASTDDS_BUILTIN_TRANSPORTS="UDPv4"),    # no shm left by a SIGKILL
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    killed_at = []

    def kill():
        killed_at.append(time.time_ns())
        process.send_signal(signal.SIGKILL)

    try:
        published = publish_probes(context, seconds=3.0, kill=kill)
        process.wait(timeout=10)
    finally:
        process.kill()
        process.communicate()
    assert process.returncode == -signal.SIGKILL
    ours = list(bagfmt.read_messages(directory))
    assert standard_reader_counts(directory) == {
        "mcap seeking": len(ours), "mcap streaming": len(ours), "rosbags": len(ours)}
    for topic in PROBES:
        counters = [counter(m.data) for m in ours if m.topic == topic]
        assert len(counters) > 500 and counters == list(range(counters[0], counters[-1] + 1)), topic
        # the default flush (0.1 s) bounds what the kill lost; the bound here only catches a writer
        # that no longer commits chunks while recording
        assert killed_at[0] - published[counters[-1]] < 1.5e9, topic
    with Reader(directory) as reader:           # rosbags streams an unindexed file: time order needed
        store = rosbags_typestore_from_bag(reader)
        read_back = [(c.topic, int(rosbags_decode(store, raw, c.msgtype).position[0]))
                     for c, _, raw in reader.messages()]
    assert sorted(read_back) == sorted((m.topic, counter(m.data)) for m in ours)


def counter(data: bytes) -> int:
    return int(deserialize_message(data, JointState).position[0])


# ------------------------------------------------------------------------------ cut at any offset
@pytest.fixture(scope="module")
def recorded_walk(tmp_path_factory, make_module_context):
    """A 2 s synthetic walk published over DDS and recorded by a Recorder (finalised): the file and,
    from its own chunk index, where each chunk ends and how many messages it holds."""
    context = make_module_context(DOMAIN)
    source = rclpy.create_node("synthetic_controller", context=make_module_context(DOMAIN))
    run = synthetic.make_run(duration=2.0, seed=4)
    publisher = synthetic.SyntheticPublisher(source, run)
    directory = tmp_path_factory.mktemp("walk") / "walk"
    recorder = Recorder(RecorderOptions(output=directory, topics=("/controller/state", "/controller/command",
                                                                   "/diagnostics")), context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(recorder)
    spin = spin_in_thread(executor)
    try:
        wait_for(lambda: {"/controller/state", "/controller/command", "/diagnostics"} <= set(recorder.subscribed),
                 10.0, "the recorder to subscribe")
        time.sleep(0.5)
        publisher.start()
        publisher.wait()
        time.sleep(0.3)
    finally:
        executor.shutdown()
        spin.join()
        recorder.close()
        recorder.destroy_node()
    (file,) = bagfmt.bag_files(directory)
    chunks = chunk_ends_and_counts(file)
    assert len(chunks) >= 8         # committed every 0.1 s: cuts fall between many chunks
    return directory, file.read_bytes(), chunks


def chunk_ends_and_counts(file) -> list[tuple[int, int]]:
    """(offset where the chunk record ends, its messages) per chunk, from the summary's chunk index."""
    with open(file, "rb") as handle:
        reader = make_reader(handle)
        ends = []
        for index in reader.get_summary().chunk_indexes:
            handle.seek(index.chunk_start_offset)
            record = next(StreamReader(handle, skip_magic=True, emit_chunks=True).records)
            ends.append((index.chunk_start_offset + index.chunk_length,
                         sum(1 for r in breakup_chunk(record) if type(r).__name__ == "Message")))
    return ends


def expected_recovered(chunks, cut: int) -> int:
    return sum(count for end, count in chunks if end <= cut)


def cut_bag(recorded_walk, cut: int, folder):
    directory, data, _ = recorded_walk
    shutil.rmtree(folder, ignore_errors=True)
    shutil.copytree(directory, folder)
    (file,) = bagfmt.bag_files(folder)
    file.write_bytes(data[:cut])
    return folder


def one_line(text: str) -> str:
    lines = [line for line in text.splitlines() if line.strip()]
    assert len(lines) == 1 and "Traceback" not in text, text
    return lines[0]


# where to cut: a fraction of the file, or a few bytes off its end (inside the footer, the magic)
CUTS = st.one_of(st.floats(0.0, 1.0), st.integers(-64, -1))


def cut_offset(spec, size: int) -> int:
    return size + spec if isinstance(spec, int) else int(spec * size)


PROPERTY = settings(max_examples=30, deadline=None, database=None,
                    suppress_health_check=[HealthCheck.function_scoped_fixture])


@PROPERTY
@given(spec=CUTS)
def test_replay_of_a_cut_bag_publishes_what_it_recovered_and_says_so(recorded_walk, spec, tmp_path,
                                                                     capsys, monkeypatch):
    _, data, chunks = recorded_walk
    cut = cut_offset(spec, len(data))
    folder = cut_bag(recorded_walk, cut, tmp_path / "cut")
    expected = expected_recovered(chunks, cut)
    monkeypatch.setenv("ROS_DOMAIN_ID", str(DOMAIN))
    status = replay.main(["replay", str(folder), "--rate", "1000", "--delay", "0"])
    out, err = capsys.readouterr()
    if expected == 0:
        assert status != 0 and "no messages could be read" in one_line(err), (cut, err)
        return
    assert status == 0, (cut, out, err)
    assert f"'published': {expected}," in out, (cut, expected, out)
    if cut < len(data):
        assert f"recovered {expected} messages" in one_line(err), (cut, err)


@settings(PROPERTY, max_examples=12)
@given(spec=CUTS)
def test_analysis_of_a_cut_bag_reads_what_it_recovered_and_never_raises(recorded_walk, spec, tmp_path,
                                                                        capsys):
    _, data, chunks = recorded_walk
    cut = cut_offset(spec, len(data))
    folder = cut_bag(recorded_walk, cut, tmp_path / "cut")
    expected = expected_recovered(chunks, cut)
    status = analysis.main([str(folder), "-o", str(tmp_path / "out")])
    _, err = capsys.readouterr()
    assert "Traceback" not in err
    if cut == len(data):
        assert status == 0 and not err.strip(), err
        return
    # what was recovered is said, then the analysis's outcome: its outputs, or (too little left to
    # analyse) one line on why not
    assert f"recovered {expected} messages" in err.splitlines()[0], (cut, err)
    assert status == 0 or (status == 2 and len(err.strip().splitlines()) <= 2), (cut, status, err)


def test_a_cut_bag_loads_exactly_its_complete_chunks(recorded_walk, tmp_path):
    """load_run keeps the messages of every complete chunk, at offsets across the whole file."""
    _, data, chunks = recorded_walk
    for end, _ in chunks[len(chunks) // 2:]:
        folder = cut_bag(recorded_walk, end + 1, tmp_path / "cut")
        loaded = analysis.load_run(folder)
        state_and_command = len(loaded.state.stamp) + len(loaded.command.stamp)
        diagnostics = len(loaded.diagnostics)
        assert state_and_command + diagnostics == expected_recovered(chunks, end + 1)
        assert loaded.recovery and f"recovered {expected_recovered(chunks, end + 1)} messages" in loaded.recovery[0]
    assert np.all(np.diff([end for end, _ in chunks]) > 0)


# ------------------------------------------------------------------------------ not a bag at all
def run_cli(module: str, *args) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", module, *map(str, args)], env=subprocess_env(DOMAIN),
                          capture_output=True, text=True, timeout=120)


GARBAGE_METADATA = {
    "binary": b"\x00\xff\xfe garbage \x9c\x00",
    "unclosed": b"rosbag2_bagfile_information: {version: 9, files: [\n",
    "a string": b"just some words\n",
    "no file list": b"rosbag2_bagfile_information:\n  relative_file_paths: 7\n",
}


@pytest.mark.parametrize("tool", ["hzd_logging.replay", "hzd_logging.analysis"])
@pytest.mark.parametrize("kind", sorted(GARBAGE_METADATA))
def test_a_broken_metadata_yaml_is_refused_in_one_line(recorded_walk, tmp_path, tool, kind):
    folder = cut_bag(recorded_walk, len(recorded_walk[1]), tmp_path / "bag")
    (folder / "metadata.yaml").write_bytes(GARBAGE_METADATA[kind])
    result = run_cli(tool, folder)
    assert result.returncode != 0
    assert "metadata.yaml" in one_line(result.stderr)


@pytest.mark.parametrize("tool", ["hzd_logging.replay", "hzd_logging.analysis", "hzd_logging.recorder --reindex"])
def test_random_bytes_are_refused_in_one_line(recorded_walk, tmp_path, tool):
    folder = cut_bag(recorded_walk, len(recorded_walk[1]), tmp_path / "bag")
    (file,) = bagfmt.bag_files(folder)
    file.write_bytes(np.random.default_rng(5).bytes(200_000))
    module, *flags = tool.split()
    result = run_cli(module, *flags, folder)
    assert result.returncode != 0
    assert "is not an MCAP file" in one_line(result.stderr)
