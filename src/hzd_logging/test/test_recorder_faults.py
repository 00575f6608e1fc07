"""The recorder keeps what it has when the disk fails.

* a recorder writing onto a small real tmpfs that fills up stops cleanly: no traceback, exit status 1,
  it says how many messages it kept, and every message it kept reads back (after ``--reindex`` once
  there is space, if the full disk would not even take the footer);
* ``--reindex`` on a full disk writes (and syncs) the new file before it touches the old one: it fails
  with a one-line message and leaves the unfinished original in place (real tmpfs and injected ENOSPC);
* a write error injected into a recorder in this process stops writing at once and is counted.

The tmpfs cases need permission to mount (root, as on this project's machines and CI); elsewhere they
are skipped and the injected-error cases still run.
"""

from __future__ import annotations

import errno
import subprocess
import sys
import uuid
from contextlib import contextmanager

import pytest
from logging_support import standard_reader_counts
from test_recorder import publish_probe, start_recorder

from hzd_logging import bag as bagfmt

DOMAIN_FULL_DISK = 44


@contextmanager
def small_tmpfs(path, size: str):
    path.mkdir(parents=True, exist_ok=True)
    mounted = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(path)],
                             capture_output=True, text=True)
    if mounted.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {mounted.stderr.strip()}")
    try:
        yield path
    finally:
        subprocess.run(["umount", "-l", str(path)], check=False)


def unfinished_bag(directory, messages: int = 600):
    """A bag whose writer was 'killed': complete chunks on disk, no footer."""
    writer = bagfmt.BagWriter(directory, chunk_size=4096)
    writer.add_topic("/probe", "std_msgs/msg/String")
    for i in range(messages):
        writer.write("/probe", b"\x00\x01\x00\x00" + (8).to_bytes(4, "little") + f"m{i:06d}\x00".encode(), i * 1000)
    writer.flush()
    writer._sink.close()      # noqa: SLF001 -- what a SIGKILL leaves: the footer is never written
    return bagfmt.bag_files(directory)[0]


def test_reindex_on_a_full_disk_leaves_the_original_in_place_injected(tmp_path, monkeypatch):
    file = unfinished_bag(tmp_path / "bag")
    before = file.read_bytes()

    def disk_full(path, data):
        raise OSError(errno.ENOSPC, "No space left on device", str(path))

    monkeypatch.setattr(bagfmt, "write_durably", disk_full)
    with pytest.raises(OSError, match="No space"):
        bagfmt.reindex(tmp_path / "bag")
    assert file.read_bytes() == before
    assert not list((tmp_path / "bag").glob("*.orig")) and not list((tmp_path / "bag").glob("*.tmp"))


def test_reindex_on_a_real_full_disk_fails_cleanly_then_succeeds_with_space(tmp_path):
    with small_tmpfs(tmp_path / "disk", "1m") as disk:
        file = unfinished_bag(disk / "bag", messages=2500)
        filler = disk / "filler"
        try:                                        # take every byte that is left
            with open(filler, "wb", buffering=0) as handle:
                while True:
                    handle.write(b"\0" * 4096)
        except OSError as error:
            assert error.errno == errno.ENOSPC
        before = file.read_bytes()
        result = subprocess.run([sys.executable, "-m", "hzd_logging.recorder", "--reindex", str(disk / "bag")],
                                capture_output=True, text=True, timeout=60)
        assert result.returncode == 2 and "Traceback" not in result.stderr, result.stderr
        assert "No space" in result.stderr
        assert file.read_bytes() == before
        filler.unlink()
        metadata = bagfmt.reindex(disk / "bag")
        assert metadata["message_count"] > 0
        assert bagfmt.scan_file(file).complete


def test_a_write_error_stops_the_recording_and_is_counted(tmp_path, make_context, monkeypatch):
    from hzd_logging.recorder import Recorder, RecorderOptions

    context = make_context(DOMAIN_FULL_DISK)
    recorder = Recorder(RecorderOptions(output=tmp_path / "bag", topics=("/probe",)), context=context)
    recorder.bag.add_topic("/probe", "std_msgs/msg/String")
    recorder.subscribed["/probe"] = type("Entry", (), {"received": 0})()
    stops = []
    recorder.on_write_error = lambda: stops.append(True)
    recorder.record("/probe", b"\x00\x01\x00\x00\x02\x00\x00\x00a\x00", 1)

    def disk_full(*args, **kwargs):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(recorder.bag, "write", disk_full)
    for i in range(5):
        recorder.record("/probe", b"x", 2 + i)          # never raises
    assert stops == [True] and "No space" in recorder.write_error
    assert recorder.dropped_after_error == 5 and recorder.subscribed["/probe"].received == 1
    assert recorder.close() == ""
    recorder.destroy_node()


def test_a_recorder_on_a_disk_that_fills_up_stops_cleanly_and_keeps_its_messages(tmp_path, make_context):
    context = make_context(DOMAIN_FULL_DISK)
    with small_tmpfs(tmp_path / f"disk_{uuid.uuid4().hex[:6]}", "400k") as disk:
        process = start_recorder(disk / "bag", DOMAIN_FULL_DISK, "--flush-interval", "0.1", "--compression", "none")
        try:
            publish_probe(context, seconds=6.0)
            output, _ = process.communicate(timeout=30)
        finally:
            if process.poll() is None:
                process.kill()
                process.communicate()
        assert process.returncode == 1, output
        assert "Traceback" not in output and "stopped on a write error" in output, output
        kept = int(output.split("; kept ")[1].split(" ")[0])
        assert kept > 100, output
        # on the full disk, as it was left: every standard reader reads the same committed chunks
        left = sum(1 for _ in bagfmt.read_messages(disk / "bag"))
        assert set(standard_reader_counts(disk / "bag").values()) == {left}
        subprocess.run(["mount", "-o", "remount,size=4m", str(disk)], check=True)   # space again
        if not all(bagfmt.scan_file(file).complete for file in bagfmt.bag_files(disk / "bag")):
            bagfmt.reindex(disk / "bag")
        read_back = list(bagfmt.read_messages(disk / "bag"))
        assert len(read_back) >= kept - 200       # at most the last chunk (0.1 s at 1 kHz) is lost
