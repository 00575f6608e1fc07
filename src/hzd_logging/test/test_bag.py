"""The bag layout on its own (no DDS): definitions, rosbag2 metadata, independent readers, splits,
a file complete for the standard readers after every chunk, messages in time order, and a file cut
like a SIGKILL would leave it."""

import os
import shutil

import numpy as np
import pytest
import yaml
from logging_support import (
    hzd_interfaces_available,
    rosbags_decode,
    rosbags_typestore_from_bag,
    standard_reader_counts,
)
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rclpy.serialization import serialize_message
from sensor_msgs.msg import JointState

from hzd_logging import bag as bagfmt
from hzd_logging import msgdefs


def joint_state(i: int) -> JointState:
    message = JointState(name=["a", "b"], position=[float(i), -float(i)], velocity=[0.5 * i, 0.0])
    message.header.stamp.sec, message.header.stamp.nanosec = 100 + i // 1000, (i % 1000) * 1_000_000
    return message


def write_bag(directory, count=2000, **options):
    with bagfmt.BagWriter(directory, **options) as writer:
        writer.add_topic("/state", "sensor_msgs/msg/JointState",
                         offered_qos_profiles=[bagfmt.default_qos_dict(reliability="best_effort")])
        for i in range(count):
            writer.write("/state", serialize_message(joint_state(i)), 1_000_000_000 + i * 1_000_000, sequence=i)
    return writer


def test_full_definition_text_follows_rosbag2_layout():
    text = msgdefs.full_definition_text("diagnostic_msgs/msg/DiagnosticArray")
    sections = text.split("=" * 80 + "\n")
    assert sections[0].startswith("# This message is used to send diagnostic information")
    names = [section.splitlines()[0] for section in sections[1:]]
    # depth first, each dependency once, a definition's dependencies in sorted order
    assert names == ["MSG: diagnostic_msgs/DiagnosticStatus", "MSG: diagnostic_msgs/KeyValue",
                     "MSG: std_msgs/Header", "MSG: builtin_interfaces/Time"]
    assert msgdefs.type_hash("sensor_msgs/msg/JointState").startswith("RIHS01_")
    with pytest.raises(msgdefs.DefinitionNotFoundError):
        msgdefs.full_definition_text("no_such_pkg/msg/Thing")
    with pytest.raises(ValueError):
        msgdefs.split_type_name("not a type")


def test_bag_opens_in_rosbags_and_mcap_ros2_with_embedded_schemas_only(tmp_path):
    from rosbags.rosbag2 import Reader

    directory = tmp_path / "bag"
    write_bag(directory)
    metadata = yaml.safe_load((directory / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert metadata["version"] == 9 and metadata["storage_identifier"] == "mcap"
    assert metadata["message_count"] == 2000 and metadata["relative_file_paths"] == ["bag_0.mcap"]
    topic = metadata["topics_with_message_count"][0]
    assert topic["topic_metadata"]["offered_qos_profiles"][0]["reliability"] == "best_effort"
    assert topic["topic_metadata"]["type_description_hash"] == msgdefs.type_hash("sensor_msgs/msg/JointState")

    with open(directory / "bag_0.mcap", "rb") as handle:
        reader = make_reader(handle, decoder_factories=[DecoderFactory()])
        header = reader.get_header()
        summary = reader.get_summary()
        assert header.profile == "ros2"
        schema = next(iter(summary.schemas.values()))
        assert (schema.name, schema.encoding) == ("sensor_msgs/msg/JointState", "ros2msg")
        channel = next(iter(summary.channels.values()))
        assert channel.message_encoding == "cdr"
        assert set(channel.metadata) == {"offered_qos_profiles", "topic_type_hash"}
        assert summary.statistics.message_count == 2000
        assert summary.chunk_indexes[0].compression == "zstd"
        rosbag2_record = [m for m in reader.iter_metadata() if m.name == "rosbag2"]
        assert yaml.safe_load(rosbag2_record[0].metadata["serialized_metadata"])["message_count"] == 2000
        positions = [decoded.position[0] for _, _, _, decoded in reader.iter_decoded_messages()]
    assert positions == [float(i) for i in range(2000)]

    with Reader(directory) as reader:
        store = rosbags_typestore_from_bag(reader)
        (connection,) = reader.connections
        assert connection.ext.offered_qos_profiles[0].reliability.name == "BEST_EFFORT"
        decoded = [rosbags_decode(store, raw, connection.msgtype) for _, _, raw in reader.messages()]
    assert [m.position[1] for m in decoded] == [-float(i) for i in range(2000)]
    assert decoded[1234].header.stamp.nanosec == 234_000_000


@pytest.mark.skipif(bool(hzd_interfaces_available()), reason=hzd_interfaces_available() or "available")
def test_custom_gait_message_decodes_from_its_embedded_schema(tmp_path):
    from rosbags.rosbag2 import Reader

    from hzd_interfaces.msg import Gait

    gait = Gait(robot="amber3m", coordinates=["x", "z"], alpha=[1.0, 2.0, 3.0], phase_type="state_linear",
                step_duration=0.6, bezier_degree=5)
    with bagfmt.BagWriter(tmp_path / "g") as writer:
        writer.add_topic("/gait", "hzd_interfaces/msg/Gait")
        writer.write("/gait", serialize_message(gait), 5)
    with Reader(tmp_path / "g") as reader:
        store = rosbags_typestore_from_bag(reader)
        ((connection, _, raw),) = list(reader.messages())
        decoded = rosbags_decode(store, raw, "hzd_interfaces/msg/Gait")
    assert decoded.robot == "amber3m" and list(decoded.alpha) == [1.0, 2.0, 3.0]
    assert decoded.coordinates == ["x", "z"] and decoded.step_duration == 0.6


def test_split_by_size_and_by_duration(tmp_path):
    write_bag(tmp_path / "by_size", count=3000, chunk_size=16 * 1024, max_file_size=64 * 1024)
    files = bagfmt.bag_files(tmp_path / "by_size")
    assert len(files) >= 2
    assert all(f.stat().st_size < 64 * 1024 + 20 * 1024 for f in files)      # one chunk of slack
    assert sum(1 for _ in bagfmt.read_messages(tmp_path / "by_size")) == 3000

    write_bag(tmp_path / "by_time", count=3000, max_file_duration=1.0)       # 3 s of messages
    metadata = yaml.safe_load((tmp_path / "by_time" / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert [f["message_count"] for f in metadata["files"]] == [1000, 1000, 1000]
    assert metadata["relative_file_paths"] == ["by_time_0.mcap", "by_time_1.mcap", "by_time_2.mcap"]
    times = [m.log_time for m in bagfmt.read_messages(tmp_path / "by_time")]
    assert times == sorted(times) and len(times) == 3000


def test_writer_refuses_a_non_empty_directory_and_bad_options(tmp_path):
    write_bag(tmp_path / "bag", count=10)
    with pytest.raises(FileExistsError):
        bagfmt.BagWriter(tmp_path / "bag")
    with pytest.raises(ValueError):
        bagfmt.BagWriter(tmp_path / "other", compression="gzip")


def test_cut_file_reads_up_to_its_last_complete_chunk_and_reindexes(tmp_path):
    """A file cut in the middle of a chunk (what SIGKILL leaves) loses only that chunk."""
    from rosbags.rosbag2 import Reader

    directory = tmp_path / "cut"
    writer = bagfmt.BagWriter(directory, chunk_size=8 * 1024)
    writer.add_topic("/state", "sensor_msgs/msg/JointState")
    for i in range(1000):
        writer.write("/state", serialize_message(joint_state(i)), 1_000_000_000 + i * 1_000_000)
    size = writer.current_file.stat().st_size
    os.truncate(writer.current_file, size - 100)              # the middle of the last chunk record
    scan = bagfmt.scan_file(writer.current_file)
    assert not scan.complete and scan.error
    kept = [m.sequence for m in bagfmt.read_messages(directory)]
    assert 800 < len(kept) < 1000

    metadata = bagfmt.reindex(directory)
    assert metadata["message_count"] == len(kept)
    assert (directory / "cut_0.mcap.orig").is_file()
    with Reader(directory) as reader:
        store = rosbags_typestore_from_bag(reader)
        positions = [rosbags_decode(store, raw, "sensor_msgs/msg/JointState").position[0]
                     for _, _, raw in reader.messages()]
    assert positions == [float(i) for i in range(len(kept))]


def test_after_every_chunk_the_file_is_complete_for_every_standard_reader(tmp_path):
    """What a writer killed between two chunks leaves: mcap's seeking and streaming readers and rosbags
    read it as it is, every message older than the reorder window, in time order, although the two
    topics were written out of time order (as a recorder's executor takes them)."""
    directory = tmp_path / "live"
    writer = bagfmt.BagWriter(directory, chunk_size=4096, reorder_window=0.02)
    for topic in ("/a", "/b"):
        writer.add_topic(topic, "sensor_msgs/msg/JointState")
    jitter = np.random.default_rng(1).integers(0, 5_000_000, 300)      # /b taken up to 5 ms late
    log_times = []
    for step in range(30):
        for topic, late in (("/a", 0), ("/b", 1)):
            for i in range(10 * step, 10 * step + 10):
                log_times.append(1_000_000_000 + i * 1_000_000 - late * int(jitter[i]))
                writer.write(topic, serialize_message(joint_state(i)), log_times[-1])
        writer.flush(keep_window=True)
        snapshot = tmp_path / f"at_{step}"
        shutil.copytree(directory, snapshot)
        ours = [m.log_time for m in bagfmt.read_messages(snapshot)]
        assert ours == sorted(ours)
        assert len(ours) == sum(t <= max(log_times) - 20_000_000 for t in log_times)
        assert standard_reader_counts(snapshot) == {"mcap seeking": len(ours), "mcap streaming": len(ours),
                                                    "rosbags": len(ours)}
    assert writer.message_count == len(log_times)                  # the held ones included
    writer.close()
    assert bagfmt.scan_file(writer.current_file).complete
    assert set(standard_reader_counts(directory).values()) == {len(log_times)}
    assert writer.late_messages == 0


def test_a_message_later_than_the_reorder_window_is_kept_and_counted(tmp_path):
    writer = bagfmt.BagWriter(tmp_path / "late", reorder_window=0.01)
    writer.add_topic("/a", "sensor_msgs/msg/JointState")
    for i in range(100):
        writer.write("/a", serialize_message(joint_state(i)), i * 1_000_000)
    writer.flush(keep_window=True)                          # up to 89 ms written, 90-99 ms held
    writer.write("/a", serialize_message(joint_state(1000)), 50_000_000)
    writer.write("/a", serialize_message(joint_state(1001)), 95_000_000)     # inside the window
    writer.close()
    log_times = [m.log_time for m in bagfmt.read_messages(tmp_path / "late")]
    assert writer.late_messages == 1 and len(log_times) == 102
    assert log_times[89:93] == [89_000_000, 50_000_000, 90_000_000, 91_000_000]


def test_qos_profiles_round_trip_and_accept_v8_integers():
    profile = bagfmt.default_qos_dict(reliability="best_effort", durability="transient_local")
    assert bagfmt.parse_qos_profiles(bagfmt.qos_profiles_yaml([profile])) == [profile]
    v8 = "- history: 1\n  depth: 5\n  reliability: 2\n  durability: 1\n"
    parsed = bagfmt.parse_qos_profiles(v8)[0]
    assert (parsed["history"], parsed["reliability"], parsed["durability"]) == (
        "keep_last", "best_effort", "transient_local")
