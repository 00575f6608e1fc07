"""AMBER-3M motor-board UDP protocol: packet layouts and pure encode/decode functions.

The real boards' format is not public; this one is the project's (ASSUMPTION). One UDP
datagram carries exactly one packet. All fields are little-endian, no padding
(``struct`` format ``<``). A packet is a header, a type-specific body and a CRC-32
(``zlib.crc32``) of every byte before the CRC.

Header (18 bytes, ``<4sBBIQ``)::

    offset size type  field
    0      4    char  magic         b"AMB3"
    4      1    u8    version       1
    5      1    u8    packet type   1 = STATE (board -> driver), 2 = COMMAND (driver -> board)
    6      4    u32   sequence      +1 per packet from this sender, wraps at 2**32
    10     8    u64   timestamp_us  sender clock, microseconds (board: time since boot / sim time)

STATE body (59 bytes, ``<4i4i2fi3fBH``), packet = 81 bytes::

    18     16   4 x i32 encoder counts        motor side, 8192 counts/rev through the 91.4286 gear;
                                              order q_hipR, q_kneeR, q_hipL, q_kneeL
    34     16   4 x i32 encoder velocities    motor-side counts per second, same order
    50     4    f32   boom x                  m, hip position along the walkway
    54     4    f32   boom z                  m, hip height above the walkway's zero
    58     4    i32   boom pitch counts       torso encoder, 8192 counts/rev through a 3:1 reduction
    62     4    f32   boom dx                 m/s
    66     4    f32   boom dz                 m/s
    70     4    f32   boom dpitch             rad/s
    74     1    u8    contact bits            bit 0 right foot, bit 1 left foot
    75     2    u16   status bits             see ``Status``: low byte faults (0 = healthy), high byte info
    77     4    u32   crc32

COMMAND body (22 bytes, ``<BBI4f``), packet = 44 bytes::

    18     1    u8    mode                    0 = CURRENT (A, motor), 1 = TORQUE (N m, joint)
    19     1    u8    flags                   bit 0 ENABLE: drive the motors; clear = zero current
    20     4    u32   state sequence          sequence of the newest STATE the command was computed
                                              from (lets the board measure the round trip)
    24     16   4 x f32 setpoints             same joint order as the encoders
    40     4    u32   crc32

Decoding never trusts the input: a wrong length, magic, version or type raises
``MalformedPacket`` (``TruncatedPacket`` when shorter than the packet), a CRC mismatch
raises ``ChecksumError``, non-finite floats raise ``MalformedPacket``. The functions are
pure (bytes in, dataclass out) and are tested on exact bytes.
"""

from __future__ import annotations

import enum
import struct
from dataclasses import dataclass

from hzd_core.framing import CRC, HEADER, Framing, require_finite  # noqa: F401 (HEADER, CRC re-exported)

# the packet errors and sequence order are shared by every driver's protocol (re-exported here)
from hzd_core.udp import (  # noqa: F401
    SEQUENCE_MODULUS,
    ChecksumError,
    MalformedPacket,
    ProtocolError,
    TruncatedPacket,
    sequence_newer,
)

MAGIC = b"AMB3"
VERSION = 1
NUM_JOINTS = 4

STATE_BODY = struct.Struct("<4i4i2fi3fBH")
COMMAND_BODY = struct.Struct("<BBI4f")


class PacketType(enum.IntEnum):
    STATE = 1
    COMMAND = 2


FRAMING = Framing(MAGIC, VERSION, PacketType)       # header, length and CRC: hzd_core.framing
STATE_SIZE = FRAMING.size(STATE_BODY)
COMMAND_SIZE = FRAMING.size(COMMAND_BODY)


class CommandMode(enum.IntEnum):
    CURRENT = 0
    TORQUE = 1


class Status(enum.IntFlag):
    """Board status bits (STATE packets). The low byte holds faults, the high byte information."""

    OK = 0
    MOTOR_FAULT = 1 << 0        # a drive reported a fault
    ESTOP = 1 << 1              # emergency stop pressed
    ENCODER_ERROR = 1 << 2
    COMMAND_TIMEOUT = 1 << 3    # enabled commands stopped arriving: watchdog holds zero current
    DISABLED = 1 << 8           # info: not driving (no command yet, or the last one cleared ENABLE)
    CURRENT_CLAMPED = 1 << 9    # info: the last command exceeded the current limit and was clamped


FAULT_MASK = 0x00FF             # bits that mean "do not trust this robot": the driver reports these


CONTACT_RIGHT = 1 << 0
CONTACT_LEFT = 1 << 1
FLAG_ENABLE = 1 << 0


@dataclass(frozen=True)
class StatePacket:
    sequence: int
    timestamp_us: int
    encoder_counts: tuple[int, int, int, int]
    encoder_velocity: tuple[int, int, int, int]      # counts per second
    boom_x: float
    boom_z: float
    boom_pitch_counts: int
    boom_dx: float
    boom_dz: float
    boom_dpitch: float
    contact_bits: int
    status: int

    @property
    def contact(self) -> tuple[bool, bool]:
        """(right_foot, left_foot)."""
        return bool(self.contact_bits & CONTACT_RIGHT), bool(self.contact_bits & CONTACT_LEFT)


@dataclass(frozen=True)
class CommandPacket:
    sequence: int
    timestamp_us: int
    mode: CommandMode
    enable: bool
    state_sequence: int
    setpoints: tuple[float, float, float, float]


def contact_bits(right: bool, left: bool) -> int:
    return (CONTACT_RIGHT if right else 0) | (CONTACT_LEFT if left else 0)


# ---------------------------------------------------------------- encoding
def encode_state(packet: StatePacket) -> bytes:
    """The 81 bytes of a STATE packet. A field out of its type's range raises ValueError."""
    try:
        body = STATE_BODY.pack(
            *packet.encoder_counts, *packet.encoder_velocity,
            packet.boom_x, packet.boom_z, packet.boom_pitch_counts,
            packet.boom_dx, packet.boom_dz, packet.boom_dpitch,
            packet.contact_bits, packet.status,
        )
        return FRAMING.frame(PacketType.STATE, packet.sequence, packet.timestamp_us, body)
    except (struct.error, ValueError) as error:
        raise ValueError(f"cannot encode {packet}: {error}") from None


def encode_command(packet: CommandPacket) -> bytes:
    """The 44 bytes of a COMMAND packet. A field out of its type's range raises ValueError."""
    flags = FLAG_ENABLE if packet.enable else 0
    try:
        body = COMMAND_BODY.pack(int(packet.mode), flags, packet.state_sequence % SEQUENCE_MODULUS,
                                 *packet.setpoints)
        return FRAMING.frame(PacketType.COMMAND, packet.sequence, packet.timestamp_us, body)
    except (struct.error, ValueError) as error:
        raise ValueError(f"cannot encode {packet}: {error}") from None


# ---------------------------------------------------------------- decoding
def packet_type(data: bytes) -> PacketType:
    """The type a datagram claims (header checks only; use decode_* to validate fully)."""
    return FRAMING.packet_type(data)


def decode_state(data: bytes) -> StatePacket:
    sequence, timestamp_us = FRAMING.check(data, PacketType.STATE, STATE_SIZE)
    fields = STATE_BODY.unpack_from(data, HEADER.size)
    counts, velocity = fields[0:4], fields[4:8]
    boom_x, boom_z, pitch_counts, boom_dx, boom_dz, boom_dpitch, contact, status = fields[8:]
    require_finite("state", (boom_x, boom_z, boom_dx, boom_dz, boom_dpitch))
    if contact & ~(CONTACT_RIGHT | CONTACT_LEFT):
        raise MalformedPacket(f"contact bits {contact:#04x} use undefined bits")
    return StatePacket(sequence, timestamp_us, tuple(counts), tuple(velocity), boom_x, boom_z, pitch_counts,
                       boom_dx, boom_dz, boom_dpitch, contact, status)


def decode_command(data: bytes) -> CommandPacket:
    sequence, timestamp_us = FRAMING.check(data, PacketType.COMMAND, COMMAND_SIZE)
    mode, flags, state_sequence, *setpoints = COMMAND_BODY.unpack_from(data, HEADER.size)
    try:
        mode = CommandMode(mode)
    except ValueError:
        raise MalformedPacket(f"unknown command mode {mode}") from None
    if flags & ~FLAG_ENABLE:
        raise MalformedPacket(f"command flags {flags:#04x} use undefined bits")
    require_finite("command", setpoints)
    return CommandPacket(sequence, timestamp_us, mode, bool(flags & FLAG_ENABLE), state_sequence, tuple(setpoints))
