"""AmberUdpHardware against a hand-played board (a real socket on 127.0.0.1)."""

import time

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from played_peer import assert_nothing_received, read_state, receive_command

from amber_driver import protocol
from amber_driver.hardware import AmberUdpHardware
from amber_driver.transmission import Transmission

TRANSMISSION = Transmission.from_file()


def state_packet(sequence: int, *, joints=(0.1, 0.4, -0.2, 0.3), joint_rates=(1.0, -0.5, 0.25, 0.0),
                 boom=(0.3, 0.85, 0.05), boom_rates=(0.4, -0.01, 0.2), contact=(True, False), status=0,
                 answering=None) -> bytes:
    """A STATE; ``answering``: a hardware whose newest command it answers (None: answering nothing)."""
    echoes = {} if answering is None else {"boot_nonce": 7, "session_echo": answering.session,
                                           "command_echo": answering.last_command_sequence}
    return protocol.encode_state(protocol.StatePacket(
        sequence=sequence, timestamp_us=sequence * 1000,
        encoder_counts=tuple(int(c) for c in TRANSMISSION.joint_angle_to_counts(joints)),
        encoder_velocity=tuple(int(round(r * TRANSMISSION.joint_counts_per_radian)) for r in joint_rates),
        boom_x=boom[0], boom_z=boom[1], boom_pitch_counts=TRANSMISSION.pitch_to_counts(boom[2]),
        boom_dx=boom_rates[0], boom_dz=boom_rates[1], boom_dpitch=boom_rates[2],
        contact_bits=protocol.contact_bits(*contact), status=status, **echoes))


@pytest.fixture
def rig(udp_socket):
    """(hardware, board socket): the hardware is configured, not active."""
    board = udp_socket()
    board.settimeout(0.2)
    hardware = AmberUdpHardware(board_port=board.getsockname()[1], state_timeout=0.005)
    hardware.configure()
    yield hardware, board
    hardware.close()


@pytest.fixture
def live_rig(udp_socket):
    """(hardware, board socket): configured, not active, one STATE already read; 1 s state limit so
    that write tests do not depend on the machine's load."""
    board = udp_socket()
    board.settimeout(0.2)
    hardware = AmberUdpHardware(board_port=board.getsockname()[1], state_timeout=1.0)
    hardware.configure()
    board.sendto(state_packet(1), hardware.local_address)
    read_new(hardware)
    yield hardware, board
    hardware.close()


def read_new(hardware, *, after_sequence=None):
    """The hardware's next state (one numbered other than ``after_sequence``)."""
    return read_state(hardware, lambda state: state.sequence != after_sequence)


# ---------------------------------------------------------------- transmission
def test_torque_current_round_trip_and_limits():
    t = TRANSMISSION
    assert t.gear_ratio == pytest.approx(91.4286) and t.joint_torque_per_amp == pytest.approx(23.13)
    assert t.motor_torque_constant == pytest.approx(23.13 / 91.4286)
    torque = np.array([-50.0, -1.0, 0.0, 33.3])
    np.testing.assert_allclose(t.current_to_torque(t.torque_to_current(torque)), torque, rtol=1e-12)
    np.testing.assert_allclose(t.torque_to_current([23.13]), [1.0])
    # 60 N m / 23.13 N m/A = 2.594 A; both limits agree, the tighter one wins.
    assert t.current_limit == pytest.approx(2.594, abs=1e-3)
    np.testing.assert_allclose(t.torque_to_current([500.0, -500.0]), [t.current_limit, -t.current_limit])
    np.testing.assert_allclose(t.current_to_torque([10.0]), [t.current_limit * 23.13])
    np.testing.assert_allclose(t.clamp_torque([80.0, -61.0, 59.0]), [59.99, -59.99, 59.0], atol=0.02)


def test_encoder_conversion():
    t = TRANSMISSION
    assert t.joint_counts_per_radian == pytest.approx(8192 * 91.4286 / (2 * np.pi))
    assert t.counts_to_joint_angle(8192 * 91.4286) == pytest.approx(2 * np.pi)
    assert t.pitch_to_counts(2 * np.pi) == 8192 * 3
    angles = np.array([-1.6, 0.1, 0.777, 1.5])
    np.testing.assert_allclose(t.counts_to_joint_angle(t.joint_angle_to_counts(angles)), angles,
                               atol=0.5 / t.joint_counts_per_radian)


# ---------------------------------------------------------------- read
def test_read_gives_the_model_coordinates(rig):
    hardware, board = rig
    assert hardware.read() is None
    board.sendto(state_packet(1), hardware.local_address)
    state = read_new(hardware)
    resolution = 1.0 / TRANSMISSION.joint_counts_per_radian
    np.testing.assert_allclose(state.q, [0.3, 0.85, 0.05, 0.1, 0.4, -0.2, 0.3], atol=max(resolution, 3e-4))
    np.testing.assert_allclose(state.dq, [0.4, -0.01, 0.2, 1.0, -0.5, 0.25, 0.0], atol=1e-5)
    assert state.contact.tolist() == [True, False]
    assert state.sequence == 1 and state.status == 0
    assert state.extra["board_time"] == pytest.approx(0.001)
    assert hardware.coordinate_names == ["x", "z", "pitch", "q_hipR", "q_kneeR", "q_hipL", "q_kneeL"]


def test_only_fault_bits_reach_the_robot_state(rig):
    hardware, board = rig
    bits = protocol.Status.DISABLED | protocol.Status.CURRENT_CLAMPED
    board.sendto(state_packet(1, status=bits), hardware.local_address)
    state = read_new(hardware)
    assert state.status == 0 and state.extra["board_status_bits"] == bits
    board.sendto(state_packet(2, status=bits | protocol.Status.ESTOP), hardware.local_address)
    state = read_new(hardware, after_sequence=1)
    assert state.status == protocol.Status.ESTOP


def test_read_takes_only_the_board_address(rig, udp_socket):
    hardware, board = rig
    intruder = udp_socket()
    intruder.sendto(state_packet(5, boom=(9.0, 9.0, 0.0)), hardware.local_address)
    board.sendto(state_packet(1), hardware.local_address)
    state = read_new(hardware)
    assert state.q[0] == pytest.approx(0.3)
    assert hardware.counters().dropped_foreign == 1


def test_a_silent_board_leaves_the_old_state_and_counts_timeouts(rig):
    from hzd_core.amber3m.synthetic import make_synthetic_amber_gait, synthetic_state
    from hzd_core.control import ControllerConfig, GaitTracker, HzdController, Mode

    hardware, board = rig
    gait = make_synthetic_amber_gait()
    tracker = GaitTracker.from_gait(gait)
    controller = HzdController(tracker, ControllerConfig.for_tracker(tracker))
    q, dq = synthetic_state(gait, 0.1)
    packet = state_packet(1, joints=q[3:], joint_rates=dq[3:], boom=q[:3], boom_rates=dq[:3])
    board.sendto(packet, hardware.local_address)
    fresh = read_new(hardware)
    _, info = controller.update(fresh, fresh.stamp)      # judged at its arrival: no timing in the test
    assert info.mode is Mode.WALKING, info.reason
    assert hardware.counters().timeouts == 0

    time.sleep(0.02)                       # the board stops answering
    stale = hardware.read()
    assert stale is fresh and stale.stamp == fresh.stamp
    assert hardware.counters().timeouts == 1
    assert hardware.read() is fresh and hardware.counters().timeouts == 2
    torque, info = controller.update(stale, time.monotonic())
    assert info.mode is Mode.DAMPING and "stale" in info.reason
    np.testing.assert_array_equal(torque, np.zeros(4))   # damping from a stale state commands nothing


# ---------------------------------------------------------------- write
def activate_and_answer(hardware, board, sequence=2):
    """activate(): its disabling command comes first (the session's first); then a STATE answering it."""
    hardware.activate()
    opening = receive_command(board, protocol)
    assert not opening.enable and opening.session == hardware.session
    board.sendto(state_packet(sequence, answering=hardware), hardware.local_address)
    read_new(hardware, after_sequence=1)


def test_commands_flow_only_while_active(live_rig):
    hardware, board = live_rig
    hardware.write(np.array([1.0, 2.0, 3.0, 4.0]))
    assert_nothing_received(board)
    assert hardware.diagnostics()["dropped_commands_inactive"] == 1

    activate_and_answer(hardware, board)
    hardware.write(np.array([23.13, -11.565, 0.0, 4.0]))
    command = receive_command(board, protocol)
    assert command.enable and command.mode is protocol.CommandMode.CURRENT
    np.testing.assert_allclose(command.setpoints, [1.0, -0.5, 0.0, 4.0 / 23.13], rtol=1e-6)

    hardware.deactivate()
    stop = receive_command(board, protocol)
    assert not stop.enable and stop.setpoints == (0.0, 0.0, 0.0, 0.0)
    assert stop.sequence == command.sequence + 1
    hardware.write(np.array([1.0, 2.0, 3.0, 4.0]))
    assert_nothing_received(board)


def test_write_clamps_torques_to_the_current_limit(live_rig):
    hardware, board = live_rig
    activate_and_answer(hardware, board)
    hardware.write(np.array([100.0, -1000.0, 10.0, 0.0]))
    command = receive_command(board, protocol)
    limit = TRANSMISSION.current_limit
    assert command.enable
    np.testing.assert_allclose(command.setpoints, [limit, -limit, 10.0 / 23.13, 0.0], rtol=1e-6)
    with pytest.raises(ValueError, match="4 entries"):
        hardware.write(np.zeros(3))


def test_command_echoes_the_state_it_answers_and_torque_mode(udp_socket):
    board = udp_socket()
    hardware = AmberUdpHardware(board_port=board.getsockname()[1], command_mode=protocol.CommandMode.TORQUE,
                                state_timeout=1.0)
    hardware.configure()
    try:
        hardware.activate()
        receive_command(board, protocol)                               # the opening command
        board.sendto(state_packet(77, answering=hardware), hardware.local_address)
        read_new(hardware)
        hardware.write(np.array([70.0, -5.0, 0.0, 1.0]))
        command = receive_command(board, protocol)
        assert command.state_sequence == 77 and command.boot_echo == 7 and command.session == hardware.session
        assert command.mode is protocol.CommandMode.TORQUE
        np.testing.assert_allclose(command.setpoints, [TRANSMISSION.current_limit * 23.13, -5.0, 0.0, 1.0],
                                   rtol=1e-6)
    finally:
        hardware.close()
        hardware.close()      # safe twice


def test_activate_before_configure_is_refused():
    hardware = AmberUdpHardware(board_port=9)
    with pytest.raises(RuntimeError, match="configure"):
        hardware.activate()
    with pytest.raises(ValueError):
        AmberUdpHardware(board_port=9, state_timeout=0.0)


@settings(max_examples=200, deadline=None)
@given(counts=st.lists(st.integers(-2**31, 2**31 - 1), min_size=9, max_size=9),
       boom=st.lists(st.floats(-1e3, 1e3), min_size=5, max_size=5))
def test_state_from_packet_is_the_transmission_to_the_bit(counts, boom):
    """The tick's one-division conversion gives exactly Transmission's per-field conversions."""
    hardware = AmberUdpHardware()
    t = hardware.transmission
    packet = protocol.StatePacket(1, 0, tuple(counts[:4]), tuple(counts[4:8]), boom[0], boom[1], counts[8],
                                  boom[2], boom[3], boom[4], 1, 0)
    state = hardware.state_from_packet(packet, stamp=0.0)
    expected_q = np.concatenate(([boom[0], boom[1], t.counts_to_pitch(counts[8])], t.counts_to_joint_angle(counts[:4])))
    expected_dq = np.concatenate((boom[2:5], t.counts_to_joint_angle(counts[4:8])))
    assert np.array_equal(state.q, expected_q) and np.array_equal(state.dq, expected_dq)
