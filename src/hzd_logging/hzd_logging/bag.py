"""rosbag2's MCAP bag layout, written with the ``mcap`` package and read back tolerantly.

A bag is a directory ``<name>/`` holding ``<name>_0.mcap`` (``_1``, ... after splits) and
``metadata.yaml``, as rosbag2 (Jazzy, metadata version 9) writes them:

* MCAP profile ``ros2``; one schema per type named ``pkg/msg/Type``, encoding ``ros2msg``, data =
  the full definition text; one channel per topic, encoding ``cdr``, metadata
  ``offered_qos_profiles`` (YAML list) and ``topic_type_hash`` (RIHS01_...);
* a ``rosbag2`` metadata record (``serialized_metadata``: the bag metadata as YAML) in each file;
* ``metadata.yaml`` with ``rosbag2_bagfile_information`` beside the files.

Every file is a complete MCAP file after each chunk: each chunk, with its message indexes, goes to
the file in one write that also replaces the file's provisional end (Data End, a Footer without a
summary, the magic) with a new one (:class:`_RecordBoundarySink`), and chunks are closed by time
(:class:`BagWriter` ``flush_interval``). A writer killed with SIGKILL thus leaves a file that mcap's
seeking and streaming readers and rosbags open as it is, holding every message of its last chunk and
before; :func:`read_messages` also reads a file cut anywhere (a copy cut short) up to its last complete
chunk and says what it recovered, and :func:`reindex` rewrites unfinished files into finalised ones
(summary, indexes, statistics, the message counts in ``metadata.yaml``).
"""

from __future__ import annotations

import dataclasses
import heapq
import io
import os
import struct
import time
from collections.abc import Iterable, Iterator, Sequence
from pathlib import Path

import yaml
from mcap.data_stream import RecordBuilder
from mcap.exceptions import McapError
from mcap.records import Channel, Chunk, DataEnd, Footer, Message, Schema
from mcap.stream_reader import StreamReader, breakup_chunk
from mcap.writer import MCAP0_MAGIC as MCAP_MAGIC
from mcap.writer import CompressionType, Writer
from zstandard import ZstdError

from hzd_logging import msgdefs

METADATA_VERSION = 9
ROS_DISTRO = "jazzy"
LIBRARY = "hzd_logging 0.1.0 (mcap python writer, rosbag2 layout)"
METADATA_FILE = "metadata.yaml"
INFINITE_NS = 9223372036854775807
COMPRESSIONS = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}


# ------------------------------------------------------------------------------------------ QoS
def qos_to_dict(profile) -> dict:
    """An rclpy QoSProfile as rosbag2 (metadata v9) serialises it: policy names in lower case."""

    def duration(value) -> dict:
        nanoseconds = int(getattr(value, "nanoseconds", value))
        return {"sec": nanoseconds // 1_000_000_000, "nsec": nanoseconds % 1_000_000_000}

    return {
        "history": profile.history.name.lower(),
        "depth": int(profile.depth),
        "reliability": profile.reliability.name.lower(),
        "durability": profile.durability.name.lower(),
        "deadline": duration(profile.deadline),
        "lifespan": duration(profile.lifespan),
        "liveliness": profile.liveliness.name.lower(),
        "liveliness_lease_duration": duration(profile.liveliness_lease_duration),
        "avoid_ros_namespace_conventions": bool(profile.avoid_ros_namespace_conventions),
    }


def default_qos_dict(*, reliability: str = "reliable", durability: str = "volatile", depth: int = 10) -> dict:
    infinite = {"sec": INFINITE_NS // 1_000_000_000, "nsec": INFINITE_NS % 1_000_000_000}
    return {
        "history": "keep_last", "depth": depth, "reliability": reliability, "durability": durability,
        "deadline": dict(infinite), "lifespan": dict(infinite), "liveliness": "automatic",
        "liveliness_lease_duration": dict(infinite), "avoid_ros_namespace_conventions": False,
    }


def qos_profiles_yaml(profiles: Sequence[dict]) -> str:
    """The channel metadata string ``offered_qos_profiles`` (a YAML list, as rosbag2 writes it)."""
    return yaml.safe_dump(list(profiles), sort_keys=False).strip() if profiles else ""


def parse_qos_profiles(text_or_list) -> list[dict]:
    """Accept the YAML string of a channel or the list of metadata.yaml; integer (v8) policies too."""
    if not text_or_list:
        return []
    items = yaml.safe_load(text_or_list) if isinstance(text_or_list, str) else text_or_list
    names = {
        "history": ["system_default", "keep_last", "keep_all", "unknown"],
        "reliability": ["system_default", "reliable", "best_effort", "unknown", "best_available"],
        "durability": ["system_default", "transient_local", "volatile", "unknown", "best_available"],
        "liveliness": ["system_default", "automatic", "manual_by_node", "manual_by_topic", "unknown"],
    }
    profiles = []
    for item in items or []:
        profile = default_qos_dict()
        profile.update(item)
        for key, table in names.items():
            if isinstance(profile[key], int):
                profile[key] = table[profile[key]] if 0 <= profile[key] < len(table) else "unknown"
            profile[key] = str(profile[key]).lower()
        profiles.append(profile)
    return profiles


# ------------------------------------------------------------------------------------- writing
@dataclasses.dataclass
class TopicInfo:
    """One recorded topic: what rosbag2 keeps in ``topic_metadata``."""

    name: str
    type: str
    offered_qos_profiles: list[dict] = dataclasses.field(default_factory=list)
    type_description_hash: str = ""
    serialization_format: str = "cdr"
    message_count: int = 0


@dataclasses.dataclass
class _FileStats:
    path: str
    start_ns: int = 0
    end_ns: int = 0
    message_count: int = 0

    def add(self, log_time: int) -> None:
        if self.message_count == 0 or log_time < self.start_ns:
            self.start_ns = log_time
        self.end_ns = max(self.end_ns, log_time)
        self.message_count += 1


def _provisional_tail() -> bytes:
    """Data End, a Footer without a summary, the closing magic: the smallest ending that makes the
    records before it a complete MCAP file for every reader (mcap's seeking reader looks for the footer
    at the end of the file, rosbags insists on it, a streaming reader stops at it)."""
    builder = RecordBuilder()
    DataEnd(data_section_crc=0).write(builder)
    Footer(summary_start=0, summary_offset_start=0, summary_crc=0).write(builder)
    return builder.end() + MCAP_MAGIC


PROVISIONAL_TAIL = _provisional_tail()


class _RecordBoundarySink:
    """The MCAP writer's output file, kept a complete MCAP file at every moment.

    What the writer emits is held in memory until :meth:`commit` (called after whole chunks with
    their message indexes), then goes to the file in one ``pwrite`` together with
    :data:`PROVISIONAL_TAIL`, written over the previous commit's tail. A process killed at any moment
    leaves the previous or the new committed state (the page cache keeps what a write put there; only
    a kill inside that one write, a few microseconds per flush, can make it a short write), both
    ending in a footer, so the standard readers open the file and read every committed chunk.
    ``sync``: fdatasync after each commit, for power loss (a killed process needs no sync).
    """

    def __init__(self, path: Path, *, sync: bool = False):
        self._fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        self._committed = 0          # bytes of whole records in the file, before its tail
        self._pending = bytearray()
        self._sync = sync

    def write(self, data) -> int:
        self._pending += data
        return len(data)

    def tell(self) -> int:
        return self._committed + len(self._pending)

    def flush(self) -> None:
        """The MCAP writer's flush: a no-op, the bag commits at chunk boundaries."""

    @property
    def has_pending(self) -> bool:
        return bool(self._pending)

    def commit(self, *, final: bool = False) -> None:
        """Write the pending records (and the provisional tail, unless ``final``: the writer's own
        summary and footer are pending then). On a write error the file is cut back to the last
        commit with its tail and the records stay pending."""
        data = bytes(self._pending) + (b"" if final else PROVISIONAL_TAIL)
        try:
            _pwrite_all(self._fd, data, self._committed)
        except OSError:
            self._restore_tail()
            raise
        self._committed += len(self._pending)
        self._pending.clear()
        if final:
            os.ftruncate(self._fd, self._committed)
        if self._sync:
            os.fdatasync(self._fd)

    def _restore_tail(self) -> None:
        try:
            os.ftruncate(self._fd, self._committed)
            _pwrite_all(self._fd, PROVISIONAL_TAIL, self._committed)
        except OSError:
            pass          # the disk refuses even that: read_messages and reindex still read the chunks

    def close(self) -> None:
        if self._fd >= 0:
            os.close(self._fd)
            self._fd = -1


def _pwrite_all(fd: int, data: bytes, offset: int) -> None:
    view = memoryview(data)
    while view:
        written = os.pwrite(fd, view, offset)
        view, offset = view[written:], offset + written


@dataclasses.dataclass(order=True)
class _Held:
    log_time: int
    order: int
    topic: str = dataclasses.field(compare=False)
    data: bytes = dataclasses.field(compare=False)
    publish_time: int = dataclasses.field(compare=False)
    sequence: int = dataclasses.field(compare=False)


class BagWriter:
    """Writes a rosbag2-layout MCAP bag directory. Not thread safe: call it from one thread.

    Topics are added with :meth:`add_topic` (schemas are built from the installed .msg files unless
    given), messages with :meth:`write` (CDR bytes). Call :meth:`maybe_flush` regularly so a crash
    loses at most ``flush_interval`` + ``reorder_window`` seconds; :meth:`close` finalises.

    Messages are held for ``reorder_window`` seconds of log time and written in log-time order: a
    recorder takes messages of different topics in the executor's order, not in the order they
    arrived, and a reader that streams an unfinished file (rosbags) refuses messages out of time
    order. Every file is a complete MCAP file after each chunk (:class:`_RecordBoundarySink`).
    """

    def __init__(
        self,
        directory,
        *,
        compression: str = "zstd",
        chunk_size: int = 256 * 1024,
        flush_interval: float = 0.1,
        reorder_window: float = 0.02,
        max_file_size: int = 0,
        max_file_duration: float = 0.0,
        custom_data: dict | None = None,
        sync: bool = False,
    ):
        if compression not in COMPRESSIONS:
            raise ValueError(f"compression must be one of {sorted(COMPRESSIONS)}, got {compression!r}")
        if reorder_window < 0:
            raise ValueError(f"reorder_window must be >= 0, got {reorder_window}")
        self.directory = Path(directory)
        if self.directory.exists() and any(self.directory.iterdir()):
            raise FileExistsError(f"bag directory {self.directory} exists and is not empty")
        self.directory.mkdir(parents=True, exist_ok=True)
        self.compression = compression
        self.chunk_size = int(chunk_size)
        self.flush_interval = float(flush_interval)
        self.reorder_window_ns = int(reorder_window * 1e9)
        self.max_file_size = int(max_file_size)
        self.max_file_duration_ns = int(max_file_duration * 1e9)
        self.custom_data = dict(custom_data or {})
        self.sync = sync
        self.topics: dict[str, TopicInfo] = {}
        self._definitions: dict[str, str] = {}
        self._files: list[_FileStats] = []
        self._writer: Writer | None = None
        self._sink: _RecordBoundarySink | None = None
        self._schema_ids: dict[str, int] = {}
        self._channel_ids: dict[str, int] = {}
        self._last_flush = time.monotonic()
        self._pending_bytes = 0      # message bytes in the chunk being built (not yet in the file)
        self._held: list[_Held] = []     # heap by log time: messages not yet given to the MCAP writer
        self._held_bytes = 0
        self._received = 0
        self._newest_log_time = 0
        self._last_written_log_time = 0
        self.late_messages = 0       # written after a message with a later log time (beyond the window)
        self.closed = False
        self._open_file()
        self.write_metadata_yaml()

    # -- files
    @property
    def current_file(self) -> Path:
        return self.directory / self._files[-1].path

    def _open_file(self) -> None:
        name = f"{self.directory.name}_{len(self._files)}.mcap"
        self._files.append(_FileStats(path=name))
        self._sink = _RecordBoundarySink(self.directory / name, sync=self.sync)
        self._writer = Writer(
            self._sink, chunk_size=self.chunk_size, compression=COMPRESSIONS[self.compression],
        )
        self._writer.start(profile="ros2", library=LIBRARY)
        self._schema_ids.clear()
        self._channel_ids.clear()
        for topic in self.topics.values():
            self._register(topic)
        self._sink.commit()

    def _close_file(self) -> None:
        self._writer.add_metadata("rosbag2", {
            "serialized_metadata": yaml.safe_dump(self.bag_metadata(), sort_keys=False),
            "ROS_DISTRO": ROS_DISTRO,
        })
        self._writer.finish()
        self._sink.commit(final=True)
        self._sink.close()
        self._writer = None

    def split(self) -> None:
        """Finish the current file and continue in the next one (``<name>_<n+1>.mcap``)."""
        self._close_file()
        self._open_file()
        self.write_metadata_yaml()

    # -- topics and messages
    def add_topic(
        self,
        name: str,
        type_name: str,
        *,
        offered_qos_profiles: Sequence[dict] = (),
        type_description_hash: str | None = None,
        definition: str | None = None,
    ) -> TopicInfo:
        if name in self.topics:
            return self.topics[name]
        type_name = msgdefs.canonical_type_name(type_name)
        if type_name not in self._definitions:
            self._definitions[type_name] = definition if definition is not None else msgdefs.full_definition_text(
                type_name)
        if type_description_hash is None:
            type_description_hash = msgdefs.type_hash(type_name)
        topic = TopicInfo(name, type_name, [dict(p) for p in offered_qos_profiles], type_description_hash)
        self.topics[name] = topic
        self._register(topic)
        self.write_metadata_yaml()
        return topic

    def _register(self, topic: TopicInfo) -> None:
        if topic.type not in self._schema_ids:
            self._schema_ids[topic.type] = self._writer.register_schema(
                topic.type, "ros2msg", self._definitions[topic.type].encode())
        self._channel_ids[topic.name] = self._writer.register_channel(
            topic.name, "cdr", self._schema_ids[topic.type], {
                "offered_qos_profiles": qos_profiles_yaml(topic.offered_qos_profiles),
                "topic_type_hash": topic.type_description_hash,
            })

    def write(self, topic: str, data: bytes, log_time: int, *, publish_time: int | None = None,
              sequence: int = 0) -> None:
        if topic not in self._channel_ids:
            raise KeyError(f"topic {topic!r} was not added to the bag")
        heapq.heappush(self._held, _Held(log_time, self._received, topic, data,
                                         log_time if publish_time is None else publish_time, sequence))
        self._received += 1
        self._held_bytes += len(data)
        self._newest_log_time = max(self._newest_log_time, log_time)
        if self._held_bytes > self.chunk_size:     # bound the memory held at high data rates
            self._release(self._newest_log_time - self.reorder_window_ns)

    def _release(self, up_to_log_time: int | None = None) -> None:
        """Give the held messages up to this log time (all: None) to the MCAP writer, oldest first,
        and commit the chunks that closed meanwhile."""
        while self._held and (up_to_log_time is None or self._held[0].log_time <= up_to_log_time):
            held = heapq.heappop(self._held)
            self._held_bytes -= len(held.data)
            self._emit(held)
        if self._sink.has_pending:
            self._sink.commit()

    def _emit(self, held: _Held) -> None:
        if self._needs_split(held.log_time, len(held.data)):
            self.split()
        if held.log_time < self._last_written_log_time:
            self.late_messages += 1
        self._last_written_log_time = max(self._last_written_log_time, held.log_time)
        self._writer.add_message(self._channel_ids[held.topic], held.log_time, held.data, held.publish_time,
                                 held.sequence & 0xFFFFFFFF)
        self._files[-1].add(held.log_time)
        self.topics[held.topic].message_count += 1
        self._pending_bytes += len(held.data) + 31      # message record overhead
        if self._pending_bytes > self.chunk_size:       # the writer has just closed the chunk
            self._pending_bytes = 0

    def _needs_split(self, log_time: int, size: int) -> bool:
        stats = self._files[-1]
        if stats.message_count == 0:
            return False
        if self.max_file_size and self._sink.tell() + self._pending_bytes + size > self.max_file_size:
            return True
        return bool(self.max_file_duration_ns and log_time - stats.start_ns >= self.max_file_duration_ns)

    def maybe_flush(self) -> bool:
        """If ``flush_interval`` has passed, write what is older than the reorder window as a
        complete chunk (messages still inside the window wait for later ones); True if it did."""
        now = time.monotonic()
        if now - self._last_flush < self.flush_interval:
            return False
        self.flush(keep_window=True)
        return True

    def flush(self, *, keep_window: bool = False) -> None:
        """Write the held messages (``keep_window``: those older than the reorder window) as a
        complete chunk and commit it to the file."""
        self._release(self._newest_log_time - self.reorder_window_ns if keep_window else None)
        self._writer.flush()
        self._sink.commit()
        self._pending_bytes = 0
        self._last_flush = time.monotonic()

    def close(self) -> None:
        if self.closed:
            return
        self._release()
        self._close_file()
        self.write_metadata_yaml()
        self.closed = True

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    # -- metadata
    @property
    def message_count(self) -> int:
        """Messages written so far, those held for ordering included."""
        return sum(f.message_count for f in self._files) + len(self._held)

    def bag_metadata(self) -> dict:
        counted = [f for f in self._files if f.message_count]
        start = min((f.start_ns for f in counted), default=0)
        end = max((f.end_ns for f in counted), default=0)
        return {
            "version": METADATA_VERSION,
            "storage_identifier": "mcap",
            "duration": {"nanoseconds": end - start},
            "starting_time": {"nanoseconds_since_epoch": start},
            "message_count": sum(f.message_count for f in self._files),
            "topics_with_message_count": [
                {"topic_metadata": {
                    "name": t.name, "type": t.type, "serialization_format": t.serialization_format,
                    "offered_qos_profiles": t.offered_qos_profiles,
                    "type_description_hash": t.type_description_hash,
                }, "message_count": t.message_count}
                for t in self.topics.values()
            ],
            "compression_format": "",
            "compression_mode": "",
            "relative_file_paths": [f.path for f in self._files],
            "files": [
                {"path": f.path, "starting_time": {"nanoseconds_since_epoch": f.start_ns},
                 "duration": {"nanoseconds": f.end_ns - f.start_ns}, "message_count": f.message_count}
                for f in self._files
            ],
            "custom_data": self.custom_data or None,
            "ros_distro": ROS_DISTRO,
        }

    def write_metadata_yaml(self) -> None:
        write_metadata_yaml(self.directory, self.bag_metadata())


def write_metadata_yaml(directory, metadata: dict) -> Path:
    """Atomically (re)write ``metadata.yaml``: a reader never sees half of it."""
    path = Path(directory) / METADATA_FILE
    temporary = path.with_suffix(".yaml.tmp")
    temporary.write_text(yaml.safe_dump({"rosbag2_bagfile_information": metadata}, sort_keys=False))
    os.replace(temporary, path)
    return path


# ------------------------------------------------------------------------------------- reading
@dataclasses.dataclass(frozen=True)
class BagMessage:
    topic: str
    type: str
    log_time: int
    publish_time: int
    sequence: int
    data: bytes


class BagError(ValueError):
    """A bag that cannot be read at all: not an MCAP file, a broken metadata.yaml."""


@dataclasses.dataclass
class FileScan:
    """What a tolerant read of one MCAP file found."""

    path: Path
    schemas: dict[int, Schema]
    channels: dict[int, Channel]
    complete: bool                  # the writer finished the file (footer with a summary)
    error: str = ""                 # why reading stopped before a footer: a file cut short
    message_count: int = 0
    first_log_time: int = 0
    last_log_time: int = 0

    def add(self, message: Message) -> None:
        first = message.log_time if self.message_count == 0 else self.first_log_time
        self.first_log_time = min(first, message.log_time)
        self.last_log_time = max(self.last_log_time, message.log_time)
        self.message_count += 1

    def note(self) -> str:
        """'' for a finished file, else one line on what was recovered from it and why it is short."""
        if self.complete:
            return ""
        span = (self.last_log_time - self.first_log_time) * 1e-9 if self.message_count else 0.0
        why = f"cut short ({self.error})" if self.error else "not finalised (its writer was stopped or killed)"
        return f"{self.path.name} {why}: recovered {self.message_count} messages, {span:.3f} s"


def recovery_notes(scans: Iterable[FileScan]) -> list[str]:
    """One line per file of a bag that was not finished, saying what was recovered from it."""
    return [note for note in (scan.note() for scan in scans) if note]


def read_bag_metadata(directory) -> dict:
    """``rosbag2_bagfile_information`` of a bag directory's metadata.yaml ({} when there is none)."""
    path = Path(directory) / METADATA_FILE
    if not path.is_file():
        return {}
    try:
        document = yaml.safe_load(path.read_text())
    except (yaml.YAMLError, UnicodeDecodeError) as error:
        raise BagError(f"{path} is not valid YAML ({_first_line(error)})") from None
    info = document.get("rosbag2_bagfile_information") if isinstance(document, dict) else None
    if not isinstance(info, dict):
        raise BagError(f"{path} has no rosbag2_bagfile_information mapping: not a rosbag2 metadata file")
    names = info.get("relative_file_paths", [])
    if not isinstance(names, list) or not all(isinstance(name, str) for name in names):
        raise BagError(f"{path}: relative_file_paths is not a list of file names")
    return info


def _first_line(error: Exception) -> str:
    return " ".join(str(error).split())


def bag_files(path) -> list[Path]:
    """The MCAP files of a bag: a directory (metadata.yaml order, else sorted) or one file."""
    path = Path(path)
    if path.is_file():
        return [path]
    if not path.is_dir():
        raise FileNotFoundError(f"no bag at {path}")
    files = [path / name for name in read_bag_metadata(path).get("relative_file_paths", [])]
    if files and all(f.is_file() for f in files):
        return files
    files = sorted(path.glob("*.mcap"), key=_split_index)
    if not files:
        raise FileNotFoundError(f"no .mcap files in {path}")
    return files


def _split_index(path: Path):
    stem = path.stem.rsplit("_", 1)
    return (int(stem[1]) if len(stem) == 2 and stem[1].isdigit() else 0, path.name)


def iter_file(path, scan: FileScan) -> Iterator[Message]:
    """Messages of one MCAP file in file order, read lazily chunk by chunk; fills ``scan`` as it goes
    and stops cleanly where a killed writer left off (``scan.error`` says why). A file that does not
    begin with the MCAP magic raises :class:`BagError`."""
    with open(path, "rb") as handle:
        head = handle.read(len(MCAP_MAGIC))
        if not MCAP_MAGIC.startswith(head):
            raise BagError(f"{path} is not an MCAP file (it does not begin with the MCAP magic)")
        handle.seek(0)
        reader = StreamReader(handle, skip_magic=False, emit_chunks=True)
        try:
            for record in reader.records:
                for inner in (breakup_chunk(record, validate_crc=True) if isinstance(record, Chunk) else (record,)):
                    if isinstance(inner, Schema):
                        scan.schemas[inner.id] = inner
                    elif isinstance(inner, Channel):
                        scan.channels[inner.id] = inner
                    elif isinstance(inner, Message):
                        scan.add(inner)
                        yield inner
                    elif isinstance(inner, Footer):
                        scan.complete = inner.summary_start != 0
        except (McapError, EOFError, ValueError, OSError, RuntimeError, struct.error, ZstdError) as error:
            # a file cut short (or damaged after its last good record)
            scan.error = f"{type(error).__name__}: {_first_line(error)}" if str(error) else type(error).__name__
            scan.complete = False        # a footer followed by a cut magic: bytes are missing all the same


def scan_file(path, *, on_message=None) -> FileScan:
    """Read every complete record of one MCAP file, stopping cleanly where a killed writer left off.

    ``on_message(scan, message_record)`` is called for each message in file order.
    """
    path = Path(path)
    scan = FileScan(path=path, schemas={}, channels={}, complete=False)
    for message in iter_file(path, scan):
        if on_message is not None:
            on_message(scan, message)
    return scan


def read_messages(path, *, topics: Iterable[str] | None = None,
                  scans: list[FileScan] | None = None) -> Iterator[BagMessage]:
    """Messages of a bag (directory or file) in recorded (file) order, streamed chunk by chunk,
    tolerant of a file cut short; each file's :class:`FileScan` is appended to ``scans``."""
    wanted = None if topics is None else set(topics)
    for file in bag_files(path):
        scan = FileScan(path=file, schemas={}, channels={}, complete=False)
        if scans is not None:
            scans.append(scan)
        for message in iter_file(file, scan):
            channel = scan.channels.get(message.channel_id)
            if channel is None or (wanted is not None and channel.topic not in wanted):
                continue
            schema = scan.schemas.get(channel.schema_id)
            yield BagMessage(channel.topic, schema.name if schema else "", message.log_time,
                             message.publish_time, message.sequence, bytes(message.data))


def bag_topics(path, *, scans: list[FileScan] | None = None) -> dict[str, TopicInfo]:
    """Topics (name -> TopicInfo with QoS, hash and message counts) found in a bag's files; each
    file's :class:`FileScan` is appended to ``scans``."""
    topics: dict[str, TopicInfo] = {}
    for file in bag_files(path):
        counts: dict[int, int] = {}

        def count(scan: FileScan, message: Message, counts=counts) -> None:
            counts[message.channel_id] = counts.get(message.channel_id, 0) + 1

        scan = scan_file(file, on_message=count)
        if scans is not None:
            scans.append(scan)
        for channel_id, channel in scan.channels.items():
            schema = scan.schemas.get(channel.schema_id)
            topic = topics.setdefault(channel.topic, TopicInfo(
                channel.topic, schema.name if schema else "",
                parse_qos_profiles(channel.metadata.get("offered_qos_profiles", "")),
                channel.metadata.get("topic_type_hash", ""), channel.message_encoding))
            topic.message_count += counts.get(channel_id, 0)
    return topics


def bag_schemas(path) -> dict[str, str]:
    """Type name -> embedded full definition text, over all files of a bag."""
    schemas: dict[str, str] = {}
    for file in bag_files(path):
        for schema in scan_file(file).schemas.values():
            schemas.setdefault(schema.name, schema.data.decode())
    return schemas


# ------------------------------------------------------------------------------------ recovery
def reindex(directory, *, keep_original: bool = True) -> dict:
    """Rewrite the unfinished MCAP files of a bag (writer killed) into finalised ones, and
    ``metadata.yaml`` from what the files hold (like ``ros2 bag reindex``).

    Every message of every complete chunk is kept; the partial chunk at the end of a killed file
    cannot be decoded and is dropped. With ``keep_original`` the unfinished file stays as
    ``<file>.orig``. Returns the new metadata.
    """
    directory = Path(directory)
    files = sorted(directory.glob("*.mcap"), key=_split_index)
    if not files:
        raise FileNotFoundError(f"no .mcap files in {directory}")
    per_file = []
    for file in files:
        scan = scan_file(file)
        if not scan.complete:
            _rewrite_finalised(file, keep_original=keep_original)
        per_file.append(file.name)
    topics = bag_topics(directory)
    stats = [_file_stats(directory / name) for name in per_file]
    counted = [s for s in stats if s.message_count]
    start = min((s.start_ns for s in counted), default=0)
    end = max((s.end_ns for s in counted), default=0)
    metadata = {
        "version": METADATA_VERSION, "storage_identifier": "mcap",
        "duration": {"nanoseconds": end - start}, "starting_time": {"nanoseconds_since_epoch": start},
        "message_count": sum(s.message_count for s in stats),
        "topics_with_message_count": [
            {"topic_metadata": {"name": t.name, "type": t.type, "serialization_format": t.serialization_format,
                                "offered_qos_profiles": t.offered_qos_profiles,
                                "type_description_hash": t.type_description_hash},
             "message_count": t.message_count} for t in topics.values()],
        "compression_format": "", "compression_mode": "",
        "relative_file_paths": per_file,
        "files": [{"path": s.path, "starting_time": {"nanoseconds_since_epoch": s.start_ns},
                   "duration": {"nanoseconds": s.end_ns - s.start_ns}, "message_count": s.message_count}
                  for s in stats],
        "custom_data": None, "ros_distro": ROS_DISTRO,
    }
    write_metadata_yaml(directory, metadata)
    return metadata


def _file_stats(path: Path) -> _FileStats:
    stats = _FileStats(path=path.name)
    scan_file(path, on_message=lambda _scan, message: stats.add(message.log_time))
    return stats


def _rewrite_finalised(path: Path, *, keep_original: bool) -> None:
    buffer = io.BytesIO()
    writer = Writer(buffer, compression=CompressionType.ZSTD)
    writer.start(profile="ros2", library=LIBRARY + " (reindexed)")
    schema_ids: dict[int, int] = {}
    channel_ids: dict[int, int] = {}

    def copy(scan: FileScan, message: Message) -> None:
        channel = scan.channels.get(message.channel_id)
        if channel is None:
            return
        if channel.id not in channel_ids:
            schema = scan.schemas.get(channel.schema_id)
            if schema is not None and schema.id not in schema_ids:
                schema_ids[schema.id] = writer.register_schema(schema.name, schema.encoding, schema.data)
            channel_ids[channel.id] = writer.register_channel(
                channel.topic, channel.message_encoding, schema_ids.get(channel.schema_id, 0), channel.metadata)
        writer.add_message(channel_ids[channel.id], message.log_time, message.data, message.publish_time,
                           message.sequence)

    scan = scan_file(path, on_message=copy)
    for channel in scan.channels.values():      # topics that got no complete message still appear
        if channel.id not in channel_ids:
            schema = scan.schemas.get(channel.schema_id)
            if schema is not None and schema.id not in schema_ids:
                schema_ids[schema.id] = writer.register_schema(schema.name, schema.encoding, schema.data)
            channel_ids[channel.id] = writer.register_channel(
                channel.topic, channel.message_encoding, schema_ids.get(channel.schema_id, 0), channel.metadata)
    writer.finish()
    # The new file is written and synced before the old one is touched: on a full disk this raises
    # and the unfinished original stays where it was (renames need no space).
    temporary = path.with_name(path.name + ".tmp")
    write_durably(temporary, buffer.getvalue())
    if keep_original:
        os.replace(path, path.with_name(path.name + ".orig"))
    os.replace(temporary, path)


def write_durably(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` and fsync it; on any error remove the partial file and raise."""
    try:
        with open(path, "wb") as handle:
            handle.write(data)
            handle.flush()
            os.fsync(handle.fileno())
    except OSError:
        path.unlink(missing_ok=True)
        raise
