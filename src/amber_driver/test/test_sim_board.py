"""sim_board as its own process, talking to AmberUdpHardware (or a hand-played driver) over loopback."""

import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from amber_driver import protocol
from amber_driver.hardware import AmberUdpHardware


@pytest.fixture
def start_board(source_environment):
    processes = []

    def start(*options, board_port: int, driver_port: int, summary: Path) -> subprocess.Popen:
        process = _start_board(options, board_port, driver_port, summary, source_environment)
        processes.append(process)
        return process

    yield start
    for process in processes:          # a failed test must not leave a board running
        if process.poll() is None:
            process.kill()
            process.wait()


def _start_board(options, board_port: int, driver_port: int, summary: Path, environment) -> subprocess.Popen:
    command = [sys.executable, "-m", "amber_driver.sim_board", "--board-port", str(board_port),
               "--driver-port", str(driver_port), "--summary", str(summary), *options]
    process = subprocess.Popen(command, env=environment, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    line = process.stdout.readline()
    assert line.startswith("sim_board listening on 127.0.0.1:"), line + process.stderr.read()
    return process


def finish(process: subprocess.Popen, summary: Path) -> dict:
    try:
        process.wait(timeout=60)
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()
    assert process.returncode == 0, process.stderr.read()
    return json.loads(summary.read_text())


def drive(hardware, process, torque) -> list[int]:
    """Answer every new state with ``torque`` until the board exits; the sequences seen."""
    sequences = []
    while process.poll() is None:
        state = hardware.read()
        if state is not None and (not sequences or state.sequence != sequences[-1]):
            sequences.append(state.sequence)
            hardware.write(torque)
        time.sleep(0.0002)
    return sequences


@pytest.fixture
def hardware(free_udp_port):
    board_port = free_udp_port()
    hardware = AmberUdpHardware(board_port=board_port)
    hardware.configure()
    hardware.activate()
    yield hardware
    hardware.close()


def test_realtime_board_and_hardware_for_one_second(hardware, start_board, tmp_path):
    summary_file = tmp_path / "summary.json"
    process = start_board("--duration", "1.0", "--stop-after-silence", "5", board_port=hardware.board_address[1],
                          driver_port=hardware.local_address[1], summary=summary_file)
    torque = np.array([5.0, -3.0, 2.0, 0.0])
    sequences = drive(hardware, process, torque)
    summary = finish(process, summary_file)

    # physics starts with the first enabled command (the board holds the robot until then)
    assert summary["ticks"] == 1000 and 0 < summary["held_ticks"] < 200
    assert summary["sim_time"] == pytest.approx((summary["ticks"] - summary["held_ticks"]) * 1e-3)
    assert len(sequences) > 100 and all(b > a for a, b in zip(sequences, sequences[1:], strict=False))
    assert sequences[-1] <= summary["last_state_sequence"] == 1000
    board_counters = summary["counters"]
    assert board_counters["received"] == summary["commands_applied"] + board_counters["superseded"]
    assert summary["commands_applied"] > 100
    assert board_counters["dropped_malformed"] == board_counters["dropped_checksum"] == 0
    assert board_counters["dropped_foreign"] == 0
    np.testing.assert_allclose(summary["applied_torque"], torque, rtol=1e-6, atol=1e-6)
    assert summary["round_trip_samples"] > 100 and summary["round_trip_us"]["p50"] > 0
    driver_counters = hardware.counters()
    assert driver_counters.dropped_malformed == driver_counters.dropped_out_of_order == 0
    assert driver_counters.received == len(sequences) + driver_counters.superseded


def test_lockstep_board_applies_exactly_the_commanded_torque(hardware, start_board, tmp_path):
    """--no-realtime: the board waits for the answer to each state, so the run is reproducible in-process."""
    from hzd_core.planar.mujoco import PlanarMujocoSim

    summary_file = tmp_path / "summary.json"
    process = start_board("--duration", "0.3", "--no-realtime", "--lockstep-timeout", "1.0",
                          board_port=hardware.board_address[1], driver_port=hardware.local_address[1],
                          summary=summary_file)
    torque = np.array([8.0, -4.0, -6.0, 3.0])
    drive(hardware, process, torque)
    summary = finish(process, summary_file)
    assert summary["ticks"] == 300 and summary["commands_applied"] == 300
    # the first STATE answers no command of the driver's session (activate's went out before the board
    # listened): the driver disables, the board holds the robot that one tick, then the torque flows
    assert summary["held_ticks"] == 1

    reference = PlanarMujocoSim()
    applied = hardware.transmission.current_to_torque(np.float32(torque / 23.13))
    for _ in range(299):
        reference.step(applied, n=2)
    np.testing.assert_allclose(summary["q"], reference.state()[0], atol=1e-9)
    # ... and the torque really moved the robot (the same run without torque ends elsewhere).
    unforced = PlanarMujocoSim()
    unforced.step(np.zeros(4), n=600)
    assert np.abs(np.array(summary["q"]) - unforced.state()[0]).max() > 0.01


def test_board_drops_and_counts_bad_commands(tmp_path, udp_socket, start_board, free_udp_port):
    driver = udp_socket()                    # play the driver by hand
    intruder = udp_socket()
    board_port = free_udp_port()
    summary_file = tmp_path / "summary.json"
    process = start_board("--duration", "0.4", board_port=board_port, driver_port=driver.getsockname()[1],
                          summary=summary_file)
    board = ("127.0.0.1", board_port)

    def command(sequence, setpoints, *, enable=True):
        return protocol.encode_command(protocol.CommandPacket(sequence, 0, protocol.CommandMode.CURRENT, enable, 0,
                                                              setpoints))

    valid = command(5, (0.5, 0.0, 0.0, 0.0))
    bad_crc = bytearray(command(6, (1.0, 1.0, 1.0, 1.0)))
    bad_crc[25] ^= 0x10
    for datagram in [valid, valid[:30], b"\xff" * 44, b"", bytes(bad_crc), command(4, (2.0,) * 4),
                     command(7, (0.2, 0.0, 0.0, 9.0))]:
        driver.sendto(datagram, board)
    intruder.sendto(command(8, (2.0,) * 4), board)
    summary = finish(process, summary_file)
    counters = summary["counters"]
    assert counters["received"] == 2
    assert counters["dropped_truncated"] == 2          # 30 bytes and the empty datagram
    assert counters["dropped_malformed"] == 3          # those two and the 0xff garbage
    assert counters["dropped_checksum"] == 1
    assert counters["dropped_out_of_order"] == 1
    assert counters["dropped_foreign"] == 1
    assert summary["last_command_sequence"] == 7
    # The board stopped driving 50 ms after the last command (its own timeout): zero torque at the end.
    assert summary["applied_torque"] == [0.0, 0.0, 0.0, 0.0]
    assert summary["status"] == protocol.Status.COMMAND_TIMEOUT      # the watchdog tripped: a fault
    # it drove while the valid commands were fresh: the pose when the watchdog stopped it is kept
    assert len(summary["driven_pose"]["q"]) == 7 and summary["driven_pose"]["q"] != summary["q"]
    first_state = protocol.decode_state(driver.recvfrom(2048)[0])
    assert first_state.sequence == 1


def test_board_starts_at_the_gaits_post_impact_state_and_stops_after_silence(tmp_path, udp_socket, start_board,
                                                                            free_udp_port):
    from hzd_core.amber3m.synthetic import make_synthetic_amber_gait

    gait = make_synthetic_amber_gait()
    gait_file = gait.save(tmp_path / "gait.yaml")
    driver = udp_socket()
    summary_file = tmp_path / "summary.json"
    process = start_board("--initial-gait", str(gait_file), "--stop-after-silence", "0.2", "--terrain", "slope:1",
                          board_port=free_udp_port(), driver_port=driver.getsockname()[1], summary=summary_file)
    summary = finish(process, summary_file)              # no --duration: silence ends it
    assert summary["commands_applied"] == 0 and summary["ticks"] > 0
    assert summary["driven_pose"] is None                # never driven
    # one STATE a tick: the longest silence a stale-state limit would see is about a period
    assert 0.5 <= summary["longest_state_silence_ms"] < 200 and summary["state_silences_over_5ms"] >= 0
    # where a silence would come from: its longest tick and its latest wake-up, both measured and bounded
    assert 0.0 < summary["longest_tick_ms"] < 200 and 0.0 <= summary["longest_late_wake_ms"] < 200
    assert len(summary["gc_collections"]) == 3 and len(summary["gc_longest_ms"]) == 3
    first = protocol.decode_state(driver.recvfrom(2048)[0])
    assert first.status == protocol.Status.DISABLED      # waiting for a driver is not a fault
    hardware = AmberUdpHardware(board_port=9)
    q = hardware.state_from_packet(first, stamp=0.0).q
    np.testing.assert_allclose(q[[0, 2, 3, 4, 5, 6]], gait.post_impact_q[[0, 2, 3, 4, 5, 6]], atol=2e-4)
    assert abs(q[1] - gait.post_impact_q[1]) < 0.01       # only moved vertically, onto the ground


@pytest.mark.parametrize("options", [["--terrain", "hills"], ["--duration", "-1"],
                                     ["--initial-gait", "/nonexistent/gait.yaml"], ["--cpu", "100000"]])
def test_bad_options_exit_with_a_message(options, source_environment):
    result = subprocess.run([sys.executable, "-m", "amber_driver.sim_board", "--board-port", "0", *options],
                            env=source_environment, capture_output=True, text=True, timeout=60)
    assert result.returncode == 2
    assert result.stderr.strip()


def test_a_keyed_link_runs_with_its_key(free_udp_port, start_board, tmp_path):
    """--link-key-file: the board tags its STATEs and takes only tagged COMMANDs; a driver with the same
    key walks it as an unkeyed one does, nothing dropped on either side."""
    key = bytes(range(32))
    key_file = tmp_path / "link.key"
    key_file.write_bytes(key)
    hardware = AmberUdpHardware(board_port=free_udp_port(), link_key=key, state_timeout=1.0)
    hardware.configure()
    hardware.activate()
    torque = np.array([6.0, -2.0, 1.0, 0.5])
    try:
        summary_file = tmp_path / "summary.json"
        process = start_board("--duration", "0.2", "--no-realtime", "--lockstep-timeout", "1.0",
                              "--link-key-file", str(key_file), board_port=hardware.board_address[1],
                              driver_port=hardware.local_address[1], summary=summary_file)
        drive(hardware, process, torque)
        summary = finish(process, summary_file)
    finally:
        hardware.close()
    assert summary["ticks"] == 200 and summary["commands_applied"] == 200
    assert summary["counters"]["dropped_unauthenticated"] == 0 and hardware.counters().dropped_unauthenticated == 0
    np.testing.assert_allclose(summary["applied_torque"], torque, rtol=1e-6)


@pytest.mark.parametrize("content", [None, b"short"])
def test_a_missing_or_short_link_key_is_refused_in_one_line(tmp_path, source_environment, content):
    key_file = tmp_path / "link.key"
    if content is not None:
        key_file.write_bytes(content)
    result = subprocess.run([sys.executable, "-m", "amber_driver.sim_board", "--link-key-file", str(key_file)],
                            capture_output=True, text=True, env=source_environment, timeout=60)
    assert result.returncode == 2
    message = result.stderr.strip().splitlines()[-1]
    assert "--link-key-file" in message and ("No such file" in message or "at least 16 bytes" in message)
