"""AMBER-3M motor-board UDP protocol: packet layouts and pure encode/decode functions.

The real boards' format is not public; this one is the project's (ASSUMPTION). One UDP
datagram carries exactly one packet. All fields are little-endian, no padding
(``struct`` format ``<``). A packet is a header, a type-specific body and a CRC-32
(``zlib.crc32``) of every byte before the CRC.

Header (18 bytes, ``<4sBBIQ``): ``hzd_core.framing``'s, with magic ``b"AMB3"`` and version 2; STATE packets
go board -> driver, COMMAND packets driver -> board; the board's clock is its time since boot (sim time).

STATE body (71 bytes, ``<4i4i2fi3fBHIII``), packet = 93 bytes::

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
    77     4    u32   boot nonce              random, non-zero, chosen by the board at boot
    81     4    u32   session echo            session of the newest COMMAND the board applied (0: none)
    85     4    u32   command echo            sequence of that COMMAND (0: none)
    89     4    u32   crc32

COMMAND body (30 bytes, ``<BBI4fII``), packet = 52 bytes::

    18     1    u8    mode                    0 = CURRENT (A, motor), 1 = TORQUE (N m, joint)
    19     1    u8    flags                   bit 0 ENABLE: drive the motors; clear = zero current
    20     4    u32   state sequence          sequence of the newest STATE the command was computed
                                              from (lets the board measure the round trip)
    24     16   4 x f32 setpoints             same joint order as the encoders
    40     4    u32   session                 random, non-zero, chosen by the driver per session
    44     4    u32   boot echo               boot nonce of the STATE the command was computed from
    48     4    u32   crc32

The nonces and echoes make every packet answer the other side's recent ones (``hzd_core.udp``): a
replayed or forged STATE that answers no recent COMMAND of this session never drives an enabled one.

Decoding never trusts the input: a wrong length, magic, version or type raises
``MalformedPacket`` (``TruncatedPacket`` when shorter than the packet), a CRC mismatch
raises ``ChecksumError``, non-finite floats raise ``MalformedPacket``. The functions are
pure (bytes in, dataclass out) and are tested on exact bytes.
"""

from __future__ import annotations

import enum
import struct
from dataclasses import dataclass

# the frame, packet errors, sequence order, packet types and shared bits are every protocol's
from hzd_core import framing
from hzd_core.framing import *  # noqa: F403 (re-exported)

NUM_JOINTS = 4
STATE_BODY, COMMAND_BODY = struct.Struct("<4i4i2fi3fBHIII"), struct.Struct("<BBI4fII")
FRAMING = framing.Framing(b"AMB3", 2, framing.PacketType)      # magic, version; header, length and CRC
MAGIC, VERSION = FRAMING.magic, FRAMING.version
STATE_SIZE, COMMAND_SIZE = FRAMING.size(STATE_BODY), FRAMING.size(COMMAND_BODY)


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


@dataclass(frozen=True)
class StatePacket(framing.StateEchoes, framing.FootContacts):      # framing.Packet's sequence, timestamp_us, then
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
    boot_nonce: int = 0
    session_echo: int = 0
    command_echo: int = 0


@dataclass(frozen=True)
class CommandPacket(framing.CommandEchoes):                         # framing.Packet's sequence, timestamp_us, then
    mode: CommandMode
    enable: bool
    state_sequence: int
    setpoints: tuple[float, float, float, float]
    session: int = 0
    boot_echo: int = 0


# ---------------------------------------------------------------- encoding
def encode_state(packet: StatePacket) -> bytes:
    """The 93 bytes of a STATE packet. A field out of its type's range raises ValueError."""
    try:
        body = STATE_BODY.pack(
            *packet.encoder_counts, *packet.encoder_velocity,
            packet.boom_x, packet.boom_z, packet.boom_pitch_counts,
            packet.boom_dx, packet.boom_dz, packet.boom_dpitch,
            packet.contact_bits, packet.status, packet.boot_nonce, packet.session_echo,
            packet.command_echo % framing.SEQUENCE_MODULUS,
        )
        return FRAMING.frame(framing.PacketType.STATE, packet.sequence, packet.timestamp_us, body)
    except (struct.error, ValueError) as error:
        raise ValueError(f"cannot encode {packet}: {error}") from None


def encode_command(packet: CommandPacket) -> bytes:
    """The 52 bytes of a COMMAND packet. A field out of its type's range raises ValueError."""
    flags = framing.FLAG_ENABLE if packet.enable else 0
    try:
        body = COMMAND_BODY.pack(int(packet.mode), flags, packet.state_sequence % framing.SEQUENCE_MODULUS,
                                 *packet.setpoints, packet.session, packet.boot_echo)
        return FRAMING.frame(framing.PacketType.COMMAND, packet.sequence, packet.timestamp_us, body)
    except (struct.error, ValueError) as error:
        raise ValueError(f"cannot encode {packet}: {error}") from None


# ---------------------------------------------------------------- decoding
def packet_type(data: bytes) -> framing.PacketType:
    """The type a datagram claims (header checks only; use decode_* to validate fully)."""
    return FRAMING.packet_type(data)


def decode_state(data: bytes) -> StatePacket:
    sequence, timestamp_us = FRAMING.check(data, framing.PacketType.STATE, STATE_SIZE)
    fields = STATE_BODY.unpack_from(data, framing.HEADER.size)
    counts, velocity = fields[0:4], fields[4:8]
    boom_x, boom_z, pitch_counts, boom_dx, boom_dz, boom_dpitch, contact, status, *echoes = fields[8:]
    framing.require_finite("state", (boom_x, boom_z, boom_dx, boom_dz, boom_dpitch))
    framing.check_contact_bits(contact)
    return StatePacket(sequence, timestamp_us, tuple(counts), tuple(velocity), boom_x, boom_z, pitch_counts,
                       boom_dx, boom_dz, boom_dpitch, contact, status, *echoes)


def decode_command(data: bytes) -> CommandPacket:
    sequence, timestamp_us = FRAMING.check(data, framing.PacketType.COMMAND, COMMAND_SIZE)
    mode, flags, state_sequence, *setpoints, session, boot_echo = COMMAND_BODY.unpack_from(data, framing.HEADER.size)
    try:
        mode = CommandMode(mode)
    except ValueError:
        raise framing.MalformedPacket(f"unknown command mode {mode}") from None
    if flags & ~framing.FLAG_ENABLE:
        raise framing.MalformedPacket(f"command flags {flags:#04x} use undefined bits")
    framing.require_finite("command", setpoints)
    enable = bool(flags & framing.FLAG_ENABLE)
    return CommandPacket(sequence, timestamp_us, mode, enable, state_sequence, tuple(setpoints), session, boot_echo)


DECODERS = {framing.PacketType.STATE: decode_state, framing.PacketType.COMMAND: decode_command}
