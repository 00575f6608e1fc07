"""Atalante motor-driver bridge protocol: packet layouts and pure encode/decode functions.

The exoskeleton's 12 motor drivers sit on a fieldbus (EtherCAT on the real machine); a bridge
on the exoskeleton's computer exchanges one datagram per 1 kHz cycle with the controller over
UDP. The real format is not public: this one is the project's (ASSUMPTION). One UDP datagram
carries exactly one packet. All fields are little-endian, no padding (``struct`` format ``<``).
A packet is a header, a type-specific body and a CRC-32 (``zlib.crc32``) of every byte before it.

Joint order everywhere: right leg then left leg, each hip_sagittal, hip_frontal,
hip_transverse, knee, ankle_sagittal, ankle_frontal (``atalante.yaml``).

Header (18 bytes, ``<4sBBIQ``): ``hzd_core.framing``'s, with magic ``b"ATL1"`` and version 2; STATE packets
go bridge -> controller, COMMAND packets controller -> bridge; the bridge's clock is its time since boot
(sim time).

COMMAND body (62 bytes, ``<BBI12fII``), packet = 84 bytes::

    18     1    u8    flags                   bit 0 ENABLE: drive the motors; clear = zero current
    19     1    u8    reserved                must be 0
    20     4    u32   state sequence          sequence of the newest STATE the command was computed
                                              from (lets the bridge measure the round trip)
    24     48   12 x f32 motor currents       A, motor side (joint torque = gear * kt * current)
    72     4    u32   session                 random, non-zero, chosen by the controller per session
    76     4    u32   boot echo               boot nonce of the STATE the command was computed from
    80     4    u32   crc32

STATE body (267 bytes, ``<12i12f12f12B6d6dBHIII``), packet = 289 bytes::

    18     48   12 x i32 encoder counts       joint-side absolute encoders (counts_per_rev in the yaml)
    66     48   12 x f32 joint velocities     rad/s, the drives' velocity estimate
    114    48   12 x f32 measured currents    A, motor side, as applied by each drive
    162    12   12 x u8  drive status         per drive, see ``DriveStatus``
    174    48   6 x f64  base pose            x, y, z (m), roll, pitch, yaw (rad): the state estimator's
                                              pelvis pose, Euler convention of atalante.yaml
    222    48   6 x f64  base velocity        time derivatives of the six above
    270    1    u8    contact bits            bit 0 right foot, bit 1 left foot (sole force sensors)
    271    2    u16   status bits             see ``Status``: low byte faults (0 = healthy), high byte info
    273    4    u32   boot nonce              random, non-zero, chosen by the bridge at boot
    277    4    u32   session echo            session of the newest COMMAND the bridge applied (0: none)
    281    4    u32   command echo            sequence of that COMMAND (0: none)
    285    4    u32   crc32

The nonces and echoes make every packet answer the other side's recent ones (``hzd_core.udp``): a
replayed or forged STATE that answers no recent COMMAND of this session never drives an enabled one.

Decoding never trusts the input: a wrong length, magic, version or type raises
``MalformedPacket`` (``TruncatedPacket`` when shorter than the packet), a CRC mismatch raises
``ChecksumError``, non-finite floats and undefined flag bits raise ``MalformedPacket``.
"""

from __future__ import annotations

import enum
import struct
from dataclasses import dataclass

# the frame, packet errors, sequence order, packet types and shared bits are every protocol's
from hzd_core import framing
from hzd_core.framing import *  # noqa: F403 (re-exported)

NUM_JOINTS = 12
STATE_BODY, COMMAND_BODY = struct.Struct("<12i12f12f12B6d6dBHIII"), struct.Struct("<BBI12fII")
FRAMING = framing.Framing(b"ATL1", 2, framing.PacketType)      # magic, version; header, length and CRC
MAGIC, VERSION = FRAMING.magic, FRAMING.version
STATE_SIZE, COMMAND_SIZE = FRAMING.size(STATE_BODY), FRAMING.size(COMMAND_BODY)


class Status(enum.IntFlag):
    """Bridge status bits (STATE packets). The low byte holds faults, the high byte information."""

    OK = 0
    DRIVE_FAULT = 1 << 0        # a drive reported a fault (see its DriveStatus)
    ESTOP = 1 << 1              # emergency stop pressed
    ENCODER_ERROR = 1 << 2
    COMMAND_TIMEOUT = 1 << 3    # enabled commands stopped arriving: the watchdog holds zero current
    DISABLED = 1 << 8           # info: not driving (no command yet, or the last one cleared ENABLE)
    CURRENT_CLAMPED = 1 << 9    # info: the last command exceeded a drive's current limit and was clamped


class DriveStatus(enum.IntFlag):
    """Per-drive status bits."""

    OK = 0
    ENABLED = 1 << 0            # the drive is producing the commanded current
    CURRENT_CLAMPED = 1 << 1
    FAULT = 1 << 2


@dataclass(frozen=True)
class CommandPacket(framing.CommandEchoes):                         # framing.Packet's sequence, timestamp_us, then
    enable: bool
    state_sequence: int
    currents: tuple[float, ...]              # 12, A
    session: int = 0
    boot_echo: int = 0


@dataclass(frozen=True)
class StatePacket(framing.StateEchoes, framing.FootContacts):      # framing.Packet's sequence, timestamp_us, then
    encoder_counts: tuple[int, ...]          # 12
    joint_velocity: tuple[float, ...]        # 12, rad/s
    measured_current: tuple[float, ...]      # 12, A
    drive_status: tuple[int, ...]            # 12
    base_pose: tuple[float, ...]             # 6
    base_velocity: tuple[float, ...]         # 6
    contact_bits: int
    status: int
    boot_nonce: int = 0
    session_echo: int = 0
    command_echo: int = 0


# ---------------------------------------------------------------- encoding
def encode_command(packet: CommandPacket) -> bytes:
    _require_count("currents", packet.currents)
    flags = framing.FLAG_ENABLE if packet.enable else 0
    body = COMMAND_BODY.pack(flags, 0, packet.state_sequence % framing.SEQUENCE_MODULUS, *packet.currents,
                             packet.session, packet.boot_echo)
    return FRAMING.frame(framing.PacketType.COMMAND, packet.sequence, packet.timestamp_us, body)


def encode_state(packet: StatePacket) -> bytes:
    for name in ("encoder_counts", "joint_velocity", "measured_current", "drive_status"):
        _require_count(name, getattr(packet, name))
    if len(packet.base_pose) != 6 or len(packet.base_velocity) != 6:
        raise ValueError("base pose and velocity need 6 entries each")
    body = STATE_BODY.pack(
        *packet.encoder_counts, *packet.joint_velocity, *packet.measured_current, *packet.drive_status,
        *packet.base_pose, *packet.base_velocity, packet.contact_bits, packet.status, packet.boot_nonce,
        packet.session_echo, packet.command_echo % framing.SEQUENCE_MODULUS,
    )
    return FRAMING.frame(framing.PacketType.STATE, packet.sequence, packet.timestamp_us, body)


def check_joints(robot: str, joint_names) -> None:
    """ValueError in one line unless ``robot`` has as many joints as a packet carries."""
    if len(joint_names) != NUM_JOINTS:
        raise ValueError(f"the Atalante protocol carries {NUM_JOINTS} joints; robot {robot!r} has {len(joint_names)} "
                         f"({', '.join(joint_names)})")


def _require_count(name: str, values) -> None:
    if len(values) != NUM_JOINTS:
        raise ValueError(f"{name} needs {NUM_JOINTS} entries, got {len(values)}")


# ---------------------------------------------------------------- decoding
def packet_type(data: bytes) -> framing.PacketType:
    """The type a datagram claims (header checks only; use decode_* to validate fully)."""
    return FRAMING.packet_type(data)


def decode_command(data: bytes) -> CommandPacket:
    sequence, timestamp_us = FRAMING.check(data, framing.PacketType.COMMAND, COMMAND_SIZE)
    flags, reserved, state_sequence, *currents, session, boot_echo = COMMAND_BODY.unpack_from(data, framing.HEADER.size)
    if flags & ~framing.FLAG_ENABLE:
        raise framing.MalformedPacket(f"command flags {flags:#04x} use undefined bits")
    if reserved != 0:
        raise framing.MalformedPacket(f"reserved command byte is {reserved}, must be 0")
    framing.require_finite("command", currents)
    return CommandPacket(sequence, timestamp_us, bool(flags & framing.FLAG_ENABLE), state_sequence, tuple(currents),
                         session, boot_echo)


def decode_state(data: bytes) -> StatePacket:
    sequence, timestamp_us = FRAMING.check(data, framing.PacketType.STATE, STATE_SIZE)
    fields = STATE_BODY.unpack_from(data, framing.HEADER.size)
    n = NUM_JOINTS
    counts, velocity, current, drives = fields[0:n], fields[n:2 * n], fields[2 * n:3 * n], fields[3 * n:4 * n]
    pose, base_velocity = fields[4 * n:4 * n + 6], fields[4 * n + 6:4 * n + 12]
    contact, status, *echoes = fields[4 * n + 12:]
    framing.require_finite("state", velocity + current + pose + base_velocity)
    framing.check_contact_bits(contact)
    return StatePacket(sequence, timestamp_us, tuple(counts), tuple(velocity), tuple(current), tuple(drives),
                       tuple(pose), tuple(base_velocity), contact, status, *echoes)


DECODERS = {framing.PacketType.STATE: decode_state, framing.PacketType.COMMAND: decode_command}
