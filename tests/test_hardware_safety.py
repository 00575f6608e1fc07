"""The safety semantics of the hardware layer, the same for both robots (issue 12, part 1).

Each case runs against AMBER's motor boards and Atalante's motor-driver bridge through their real
drivers, with the peer played by hand over real UDP sockets on 127.0.0.1. The driver's clock is the
test's, so staleness is tested without sleeping:

* no ENABLE before a state has arrived, and none from a stale state: zero current, drives disabled;
* a non-finite torque is a fault (raised, drives disabled), never a silently zeroed joint;
* a replayed old STATE, however often, is never accepted as a peer restart; a fresh, strictly
  increasing numbering is.
"""

from __future__ import annotations

import socket
import time

import numpy as np
import pytest

from hzd_core.hardware import NonFiniteCommand
from hzd_core.udp import RESYNC_AFTER


class Clock:
    def __init__(self):
        self.now = 5000.0

    def __call__(self):
        return self.now


def amber_rig(peer_port, clock):
    from amber_driver import protocol
    from amber_driver.hardware import AmberUdpHardware
    from amber_driver.transmission import Transmission

    transmission = Transmission.from_file()

    def state(sequence):
        return protocol.encode_state(protocol.StatePacket(
            sequence=sequence, timestamp_us=sequence * 1000,
            encoder_counts=tuple(int(c) for c in transmission.joint_angle_to_counts((0.1, 0.4, -0.2, 0.3))),
            encoder_velocity=(0, 0, 0, 0), boom_x=0.0, boom_z=0.85, boom_pitch_counts=0, boom_dx=0.0,
            boom_dz=0.0, boom_dpitch=0.0, contact_bits=protocol.contact_bits(True, False), status=0))

    def command(data):
        packet = protocol.decode_command(data)
        return packet.enable, np.array(packet.setpoints)

    hardware = AmberUdpHardware(board_port=peer_port, state_timeout=0.005, clock=clock)
    return hardware, state, command, 4


def atalante_rig(peer_port, clock):
    from atalante_driver import protocol
    from atalante_driver.hardware import AtalanteHardware

    def state(sequence):
        return protocol.encode_state(protocol.StatePacket(
            sequence=sequence, timestamp_us=sequence * 1000, encoder_counts=(0,) * 12, joint_velocity=(0.0,) * 12,
            measured_current=(0.0,) * 12, drive_status=(1,) * 12, base_pose=(0.0, 0.0, 0.9, 0.0, 0.0, 0.0),
            base_velocity=(0.0,) * 6, contact_bits=protocol.contact_bits(True, True), status=0))

    def command(data):
        packet = protocol.decode_command(data)
        return packet.enable, np.array(packet.currents)

    hardware = AtalanteHardware(bridge_port=peer_port, state_timeout=0.005, clock=clock)
    return hardware, state, command, 12


@pytest.fixture(params=["amber", "atalante"])
def rig(request):
    """(hardware configured and active, peer socket, encode_state(seq), decode_command(bytes), joints, clock)."""
    peer = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    peer.bind(("127.0.0.1", 0))
    peer.settimeout(1.0)
    clock = Clock()
    make = amber_rig if request.param == "amber" else atalante_rig
    hardware, state, command, joints = make(peer.getsockname()[1], clock)
    hardware.configure()
    hardware.activate()
    yield hardware, peer, state, command, joints, clock
    hardware.close()
    peer.close()


def deliver(hardware, peer, datagram: bytes):
    """Send one datagram to the driver and let it read; the state it holds afterwards."""
    peer.sendto(datagram, hardware.local_address)
    deadline = time.monotonic() + 1.0
    before = hardware.counters().as_dict()
    while time.monotonic() < deadline:
        state = hardware.read()
        after = hardware.counters().as_dict()
        if sum(after.values()) - after["timeouts"] > sum(before.values()) - before["timeouts"]:
            return state                      # the datagram was accepted or dropped (and counted)
        time.sleep(0.001)
    raise AssertionError("the datagram never reached the driver")


def command_sent(peer, decode):
    data, _ = peer.recvfrom(4096)
    return decode(data)


def test_no_enable_before_the_first_state(rig):
    hardware, peer, _, decode, joints, _ = rig
    hardware.write(np.full(joints, 5.0))
    enabled, setpoints = command_sent(peer, decode)
    assert not enabled and not np.any(setpoints)
    assert hardware.diagnostics()["watchdog_commands"] == 1


def test_stale_state_disables_the_drives_until_a_fresh_one_comes(rig):
    hardware, peer, state, decode, joints, clock = rig
    deliver(hardware, peer, state(1))
    hardware.write(np.full(joints, 5.0))
    enabled, setpoints = command_sent(peer, decode)
    assert enabled and np.all(setpoints > 0)
    clock.now += 0.006                                   # the peer went silent for longer than the limit
    assert hardware.read() is not None
    for _ in range(3):
        hardware.write(np.full(joints, 5.0))
        enabled, setpoints = command_sent(peer, decode)
        assert not enabled and not np.any(setpoints)
    assert hardware.diagnostics()["watchdog_commands"] == 3
    deliver(hardware, peer, state(2))                    # the peer is back: commands flow again
    hardware.write(np.full(joints, 5.0))
    enabled, _ = command_sent(peer, decode)
    assert enabled


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_a_non_finite_torque_is_a_fault_not_a_zero(rig, bad):
    hardware, peer, state, decode, joints, _ = rig
    deliver(hardware, peer, state(1))
    torque = np.full(joints, 5.0)
    torque[joints // 2] = bad
    with pytest.raises(NonFiniteCommand):
        hardware.write(torque)
    enabled, setpoints = command_sent(peer, decode)
    assert not enabled and not np.any(setpoints)
    assert hardware.diagnostics()["nonfinite_commands"] == 1


def test_a_replayed_old_state_is_never_taken_for_a_restart(rig):
    hardware, peer, state, _, _, _ = rig
    deliver(hardware, peer, state(1000))
    for _ in range(3 * RESYNC_AFTER):                    # one old packet, replayed again and again
        held = deliver(hardware, peer, state(10))
        assert held.sequence == 1000
    counters = hardware.counters()
    assert counters.resyncs == 0 and counters.dropped_out_of_order == 3 * RESYNC_AFTER


def test_a_restarted_peer_counting_up_afresh_is_accepted(rig):
    hardware, peer, state, _, _, _ = rig
    deliver(hardware, peer, state(1000))
    for sequence in range(1, RESYNC_AFTER):
        assert deliver(hardware, peer, state(sequence)).sequence == 1000
    assert deliver(hardware, peer, state(RESYNC_AFTER)).sequence == RESYNC_AFTER
    assert hardware.counters().resyncs == 1
