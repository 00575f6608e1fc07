"""Helpers shared by the hzd_logging tests (environment set up by conftest.py)."""

from __future__ import annotations

import os


def hzd_interfaces_available() -> str:
    """'' when hzd_interfaces (messages and .msg files) can be used, else why not."""
    try:
        from rclpy.serialization import serialize_message

        from hzd_interfaces.msg import Gait
        from hzd_logging import msgdefs

        msgdefs.full_definition_text("hzd_interfaces/msg/Gait")
        serialize_message(Gait())      # needs the workspace's libraries on LD_LIBRARY_PATH
    except Exception as error:  # noqa: BLE001 - any failure means: skip with the reason
        return (f"hzd_interfaces is not usable ({error}); build ros2_ws and source "
                "ros2_ws/install/setup.bash before running the tests")
    return ""


def subprocess_env(domain_id: int, **extra) -> dict:
    env = dict(os.environ)
    env["ROS_DOMAIN_ID"] = str(domain_id)
    env.update({k: str(v) for k, v in extra.items()})
    return env


def rosbags_typestore_from_bag(reader):
    """A rosbags typestore with types registered ONLY from the schemas embedded in the bag."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(Stores.EMPTY)
    for connection in reader.connections:
        store.register(get_types_from_msg(connection.msgdef.data, connection.msgtype))
    return store


def rosbags_decode(store, raw: bytes, type_name: str):
    """Deserialise with rosbags' generated decoder for the type.

    rosbags' ``deserialize_cdr`` refuses messages with more than 3 unread bytes at the end, but
    the Jazzy Fast CDR type support sizes a message as if every empty sequence of 8-byte elements
    were aligned (4 bytes each, e.g. JointState without effort), and sends that size: the tail is
    slack, not data (and Fast CDR leaves padding bytes uninitialised). So this decodes with
    rosbags' own per-type decoder; the tests compare the decoded fields with what was published.
    """
    definition = store.get_msgdef(type_name)
    little_endian = bool(raw[1])
    decoder = definition.deserialize_cdr_le if little_endian else definition.deserialize_cdr_be
    message, position = decoder(raw[4:], 0, definition.cls, store)
    assert len(raw) - 4 - position < 4 * 64, "more unread bytes than any alignment slack"
    return message


def standard_reader_counts(directory) -> dict[str, int]:
    """Messages each standard reader reads from a bag directory of one file, exactly as it is on
    disk: mcap's seeking reader (``make_reader`` on a file), mcap's streaming reader, rosbags."""
    from pathlib import Path

    from mcap.reader import NonSeekingReader, make_reader
    from rosbags.rosbag2 import Reader

    (file,) = sorted(Path(directory).glob("*.mcap"))
    counts = {}
    with open(file, "rb") as handle:
        counts["mcap seeking"] = sum(1 for _ in make_reader(handle).iter_messages(log_time_order=False))
    with open(file, "rb") as handle:
        counts["mcap streaming"] = sum(1 for _ in NonSeekingReader(handle).iter_messages(log_time_order=False))
    with Reader(directory) as reader:
        counts["rosbags"] = sum(1 for _ in reader.messages())
    return counts
