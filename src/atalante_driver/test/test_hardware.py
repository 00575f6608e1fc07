"""AtalanteHardware against a bridge played by hand over real UDP sockets on 127.0.0.1."""

import math

import numpy as np
import pytest
from played_peer import assert_nothing_received, read_state, receive_command

from atalante_driver import protocol
from atalante_driver.hardware import AtalanteHardware
from atalante_driver.transmission import Transmission
from hzd_core.atalante.model import build_model
from hzd_core.hardware import NonFiniteCommand

MODEL = build_model()
TRANSMISSION = Transmission.from_model(MODEL)


class FakeClock:
    """The driver's clock, advanced by the test: the watchdog is tested without sleeping."""

    def __init__(self):
        self.now = 1000.0

    def __call__(self):
        return self.now


def state_bytes(sequence: int, *, counts=None, status=int(protocol.Status.OK), answering=None) -> bytes:
    """A STATE; ``answering``: a hardware whose newest command it answers (None: answering nothing)."""
    counts = tuple(range(0, 12000, 1000)) if counts is None else counts
    echoes = {} if answering is None else {"boot_nonce": 7, "session_echo": answering.session,
                                           "command_echo": answering.last_command_sequence}
    return protocol.encode_state(protocol.StatePacket(
        sequence=sequence, timestamp_us=sequence * 1000, encoder_counts=counts,
        joint_velocity=tuple(0.1 * i for i in range(12)), measured_current=(1.5,) * 12, drive_status=(1,) * 12,
        base_pose=(0.5, -0.01, 0.92, 0.02, -0.04, 0.1), base_velocity=(0.2, 0.0, 0.0, 0.0, 0.0, 0.01),
        contact_bits=protocol.contact_bits(False, True), status=status, **echoes))


@pytest.fixture
def rig(udp_socket):
    """(hardware, the bridge's socket, the driver's clock); the hardware is configured, not active."""
    bridge = udp_socket()
    clock = FakeClock()
    hardware = AtalanteHardware(bridge_port=bridge.getsockname()[1], model=MODEL, clock=clock)
    hardware.configure()
    yield hardware, bridge, clock
    hardware.close()


def give_state(hardware, bridge, sequence: int, *, answering=False, **fields):
    """The bridge's STATE ``sequence`` (answering the hardware's newest command, or nothing), read."""
    bridge.sendto(state_bytes(sequence, answering=hardware if answering else None, **fields), hardware.local_address)
    return read_state(hardware, lambda state: state.sequence == sequence)


def activate(hardware, bridge, sequence: int = 1):
    """activate(): its disabling command (the session's first) comes at once; then a STATE answering it."""
    hardware.activate()
    opening = receive_command(bridge, protocol)
    assert not opening.enable and opening.currents == (0.0,) * 12 and opening.session == hardware.session
    give_state(hardware, bridge, sequence, answering=True)


def test_read_converts_the_state_to_model_coordinates(rig):
    hardware, bridge, clock = rig
    assert hardware.read() is None
    state = give_state(hardware, bridge, 5)
    assert state.stamp == clock.now
    np.testing.assert_allclose(state.q[:6], [0.5, -0.01, 0.92, 0.02, -0.04, 0.1])
    # joint-side absolute encoders: angle = counts / 524288 * 2 pi
    np.testing.assert_allclose(state.q[6:], np.arange(0, 12000, 1000) / 524288 * 2 * math.pi)
    np.testing.assert_allclose(state.dq[6:], 0.1 * np.arange(12), rtol=1e-6)
    assert state.dq[0] == pytest.approx(0.2)
    assert list(state.contact) == [False, True]
    np.testing.assert_allclose(state.extra["measured_current"], 1.5)
    assert state.extra["bridge_time"] == pytest.approx(0.005)
    assert hardware.coordinate_names == list(MODEL.coordinates)


def test_only_fault_bits_reach_the_state_status(rig):
    hardware, bridge, _ = rig
    info = protocol.Status.DISABLED | protocol.Status.CURRENT_CLAMPED
    assert give_state(hardware, bridge, 1, status=int(info)).status == 0
    state = give_state(hardware, bridge, 2, status=int(info | protocol.Status.ESTOP))
    assert state.status == protocol.Status.ESTOP
    assert state.extra["bridge_status_bits"] == int(info | protocol.Status.ESTOP)


def test_commands_flow_only_while_active(rig):
    hardware, bridge, _ = rig
    give_state(hardware, bridge, 1)
    hardware.write(np.ones(12))
    assert hardware.dropped_commands_inactive == 1
    assert_nothing_received(bridge)
    activate(hardware, bridge, 2)
    hardware.write(np.ones(12))
    assert receive_command(bridge, protocol).enable
    hardware.deactivate()
    stop = receive_command(bridge, protocol)                     # deactivating sends a disabling zero at once
    assert not stop.enable and stop.currents == (0.0,) * 12
    hardware.write(np.ones(12))
    assert hardware.dropped_commands_inactive == 2
    assert_nothing_received(bridge)


def test_torque_becomes_motor_current_through_gear_and_torque_constant(rig):
    hardware, bridge, _ = rig
    activate(hardware, bridge)
    torque = np.linspace(-15.0, 15.0, 12)            # small: below every clamp and the rate limit
    hardware.write(torque)
    sent = receive_command(bridge, protocol)
    expected = torque / (MODEL.actuator_array("gear_ratio") * MODEL.actuator_array("torque_constant"))
    assert np.max(np.abs(expected)) < 2.0
    np.testing.assert_allclose(sent.currents, expected, rtol=1e-6)
    assert sent.state_sequence == 1
    np.testing.assert_allclose(hardware.last_command_torque, torque, rtol=1e-9)


def test_current_ramps_at_the_rate_limit_and_stops_at_the_clamps(rig):
    hardware, bridge, _ = rig
    activate(hardware, bridge)
    huge = np.full(12, 1e4)
    sent = []
    for _ in range(12):
        hardware.write(huge)
        sent.append(np.array(receive_command(bridge, protocol).currents))
    # +2 A per tick from zero...
    np.testing.assert_allclose(sent[0], 2.0)
    np.testing.assert_allclose(sent[3], 8.0)
    # ...up to the lower of the current clamp and the torque clamp / (gear * kt)
    final_current = np.minimum(MODEL.actuator_array("max_current"),
                               MODEL.actuator_array("torque") / MODEL.actuator_array("torque_per_amp"))
    np.testing.assert_allclose(sent[-1], final_current, rtol=1e-6)
    assert np.all(np.abs(hardware.last_command_torque) <= MODEL.actuator_array("torque") + 1e-9)
    # and back down at the same rate
    hardware.write(-huge)
    np.testing.assert_allclose(receive_command(bridge, protocol).currents, final_current - 2.0, rtol=1e-6)


def test_stale_state_trips_the_watchdog_to_zero_current(rig):
    hardware, bridge, clock = rig
    hardware.activate()
    assert not receive_command(bridge, protocol).enable              # the opening command
    hardware.write(np.full(12, 10.0))                   # no state ever received
    first = receive_command(bridge, protocol)
    assert not first.enable and first.currents == (0.0,) * 12
    give_state(hardware, bridge, 1, answering=True)
    for _ in range(3):
        hardware.write(np.full(12, 1e4))
        receive_command(bridge, protocol)
    assert hardware.last_command_current[0] == pytest.approx(6.0)
    clock.now += hardware.state_timeout + 0.001         # the bridge went silent
    assert hardware.read().sequence == 1                 # the old state, counted as a timeout
    assert hardware.counters().timeouts == 1
    hardware.write(np.full(12, 1e4))
    tripped = receive_command(bridge, protocol)
    assert not tripped.enable and tripped.currents == (0.0,) * 12
    assert hardware.watchdog_commands == 2
    give_state(hardware, bridge, 2, answering=True)      # state is back: ramp again from zero
    hardware.write(np.full(12, 1e4))
    resumed = receive_command(bridge, protocol)
    assert resumed.enable
    np.testing.assert_allclose(resumed.currents, 2.0)


def test_bad_torque_vectors(rig):
    hardware, bridge, _ = rig
    activate(hardware, bridge)
    with pytest.raises(ValueError, match="12 entries"):
        hardware.write(np.zeros(11))
    torque = np.full(12, 10.0)
    torque[[2, 7]] = [np.nan, np.inf]
    with pytest.raises(NonFiniteCommand):          # a fault, not a silently zeroed joint
        hardware.write(torque)
    sent = receive_command(bridge, protocol)
    assert not sent.enable and sent.currents == (0.0,) * 12
    assert hardware.nonfinite_commands == 1


def test_lifecycle_order_is_enforced(udp_socket):
    hardware = AtalanteHardware(bridge_port=udp_socket().getsockname()[1], model=MODEL)
    with pytest.raises(RuntimeError, match="configure"):
        hardware.activate()
    with pytest.raises(ValueError, match="state_timeout"):
        AtalanteHardware(bridge_port=9, model=MODEL, state_timeout=0.0)
    hardware.close()
    hardware.close()                                     # safe twice


def test_transmission_conversions():
    t = TRANSMISSION
    np.testing.assert_allclose(t.current_to_torque(t.torque_to_current(np.full(12, 30.0))), 30.0)
    knee = list(t.joint_names).index("right_knee")
    assert t.torque_per_amp[knee] == pytest.approx(120.0 * 0.13)
    assert t.torque_to_current(np.full(12, 1e5))[knee] == pytest.approx(250.0 / (120.0 * 0.13))
    assert t.current_to_torque(np.full(12, 1e3))[knee] == pytest.approx(250.0)      # torque clamp
    np.testing.assert_allclose(t.rate_limit(np.zeros(12), np.full(12, -9.0)), -2.0)
    np.testing.assert_allclose(t.rate_limit(np.ones(12), np.full(12, 1.5)), 1.5)
    angles = np.linspace(-2.0, 2.0, 12)
    np.testing.assert_allclose(t.counts_to_angle(t.angle_to_counts(angles)), angles, atol=2 * math.pi / 524288)
