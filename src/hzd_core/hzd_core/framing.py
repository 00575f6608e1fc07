"""The packet framing both robot protocols share: header, length, CRC-32, finite values.

A packet is a header, a body whose layout is the protocol's business, and a CRC-32 (``zlib.crc32``,
little-endian u32) of every byte before it. ``Framing`` builds and checks that frame for one protocol
(its magic, version and packet types); decoding never trusts the input and raises the ``hzd_core.udp``
packet errors, which the endpoint counts and drops.

Header (18 bytes, ``<4sBBIQ``), the same in every protocol::

    offset size type  field
    0      4    char  magic         the protocol's
    4      1    u8    version       the protocol's
    5      1    u8    packet type   1 = STATE (robot -> controller), 2 = COMMAND (controller -> robot)
    6      4    u32   sequence      +1 per packet from this sender, wraps at 2**32
    10     8    u64   timestamp_us  sender clock, microseconds (robot: time since boot / sim time)
"""

from __future__ import annotations

import enum
import math
import re
import struct
import zlib
from dataclasses import dataclass

from hzd_core.udp import (
    SEQUENCE_MODULUS,
    ChecksumError,
    MalformedPacket,
    ProtocolError,
    TruncatedPacket,
    sequence_newer,
)

# What every protocol module re-exports (``from hzd_core.framing import *``): the frame, the packet
# errors the endpoint counts, sequence order, and the bits both protocols define the same way.
__all__ = [
    "CONTACT_LEFT", "CONTACT_RIGHT", "CRC", "FAULT_MASK", "FLAG_ENABLE", "HEADER", "SEQUENCE_MODULUS",
    "ChecksumError", "CommandEchoes", "FootContacts", "Framing", "MalformedPacket", "Packet", "PacketType",
    "ProtocolError", "StateEchoes", "TruncatedPacket",
    "check_contact_bits", "contact_bits", "field_offsets", "require_finite", "sequence_newer",
]

HEADER = struct.Struct("<4sBBIQ")
CRC = struct.Struct("<I")
_SEQUENCE_AND_TIME = struct.Struct("<IQ")     # the header after magic, version and type


class PacketType(enum.IntEnum):
    STATE = 1          # robot -> controller
    COMMAND = 2        # controller -> robot


FAULT_MASK = 0x00FF    # low byte of a STATE's status: faults ("do not trust this robot"); high byte: information
FLAG_ENABLE = 1 << 0   # COMMAND flags bit 0: drive the motors; clear = zero current, drives disabled
CONTACT_RIGHT = 1 << 0
CONTACT_LEFT = 1 << 1


@dataclass(frozen=True)
class Packet:
    """The header's fields every packet carries, first in each protocol's StatePacket and CommandPacket:
    the sender's ``sequence`` and its clock ``timestamp_us``."""

    sequence: int
    timestamp_us: int


@dataclass(frozen=True)
class StateEchoes(Packet):
    """A STATE's answering fields as ``hzd_core.udp.Answering`` reads them: the board's ``boot_nonce``
    (random, chosen at boot), and the ``session_echo`` and ``command_echo`` (session and sequence) of the
    newest COMMAND the board applied. The base of each protocol's StatePacket."""

    @property
    def nonce(self) -> int:
        return self.boot_nonce

    @property
    def echo_nonce(self) -> int:
        return self.session_echo

    @property
    def echo_sequence(self) -> int:
        return self.command_echo


@dataclass(frozen=True)
class CommandEchoes(Packet):
    """A COMMAND's answering fields as ``hzd_core.udp.Answering`` reads them: the driver's ``session``
    (random, chosen when its endpoint opens), the ``boot_echo`` of the board it answers and the
    ``state_sequence`` of the STATE it was computed from. The base of each protocol's CommandPacket."""

    @property
    def nonce(self) -> int:
        return self.session

    @property
    def echo_nonce(self) -> int:
        return self.boot_echo

    @property
    def echo_sequence(self) -> int:
        return self.state_sequence


class FootContacts:
    """The feet on the ground that a STATE's ``contact_bits`` say. Mixed into each protocol's StatePacket."""

    @property
    def contact(self) -> tuple[bool, bool]:
        """(right foot, left foot)."""
        return bool(self.contact_bits & CONTACT_RIGHT), bool(self.contact_bits & CONTACT_LEFT)


def contact_bits(right: bool, left: bool) -> int:
    return (CONTACT_RIGHT if right else 0) | (CONTACT_LEFT if left else 0)


def check_contact_bits(bits: int) -> int:
    """MalformedPacket if a STATE's contact byte uses bits no foot has."""
    if bits & ~(CONTACT_RIGHT | CONTACT_LEFT):
        raise MalformedPacket(f"contact bits {bits:#04x} use undefined bits")
    return bits


class Framing:
    """The frame of one protocol: ``Framing(b"AMB3", 1, PacketType)``."""

    def __init__(self, magic: bytes, version: int, packet_types: type[enum.IntEnum]):
        if len(magic) != 4:
            raise ValueError(f"magic must be 4 bytes, got {magic!r}")
        self.magic, self.version, self.packet_types = magic, int(version), packet_types
        # magic + version + type: the bytes every valid packet of a type starts with (check's fast path)
        self._prefixes = {kind: magic + bytes((self.version, int(kind))) for kind in packet_types}

    def size(self, body: struct.Struct) -> int:
        """Bytes of a whole packet with this body."""
        return HEADER.size + body.size + CRC.size

    def frame(self, kind, sequence: int, timestamp_us: int, body: bytes) -> bytes:
        """Header + body + CRC. A header field out of its type's range raises ValueError."""
        try:
            header = HEADER.pack(self.magic, self.version, int(kind), sequence % SEQUENCE_MODULUS, timestamp_us)
        except struct.error as error:
            raise ValueError(f"cannot encode the header: {error}") from None
        payload = header + body
        return payload + CRC.pack(zlib.crc32(payload))

    def packet_type(self, data: bytes):
        """The type a datagram claims (header checks only; ``check`` validates the whole frame)."""
        if len(data) < HEADER.size:
            raise TruncatedPacket(f"{len(data)} bytes is shorter than the {HEADER.size}-byte header")
        magic, version, kind, _, _ = HEADER.unpack_from(data)
        if magic != self.magic:
            raise MalformedPacket(f"bad magic {magic!r}, expected {self.magic!r}")
        if version != self.version:
            raise MalformedPacket(f"protocol version {version} is not supported (expected {self.version})")
        try:
            return self.packet_types(kind)
        except ValueError:
            raise MalformedPacket(f"unknown packet type {kind}") from None

    def check(self, data: bytes, expected, size: int) -> tuple[int, int]:
        """Validate header, length and CRC of a packet of type ``expected``; (sequence, timestamp_us)."""
        if len(data) == size and data[:6] == self._prefixes[expected]:
            # The 1 kHz path: a packet of the right length and type needs only its CRC checked (the
            # same verdicts as below, without building the header's fields and the type enum).
            (crc,) = CRC.unpack_from(data, size - CRC.size)
            if crc == zlib.crc32(memoryview(data)[: size - CRC.size]):
                return _SEQUENCE_AND_TIME.unpack_from(data, 6)
        kind = self.packet_type(data)
        if kind != expected:
            raise MalformedPacket(f"expected a {expected.name} packet, got {kind.name}")
        if len(data) < size:
            raise TruncatedPacket(f"{kind.name} packet of {len(data)} bytes, expected {size}")
        if len(data) > size:
            raise MalformedPacket(f"{kind.name} packet of {len(data)} bytes, expected {size}")
        (crc,) = CRC.unpack_from(data, size - CRC.size)
        computed = zlib.crc32(data[: size - CRC.size])
        if crc != computed:
            raise ChecksumError(f"crc32 {crc:#010x} does not match the computed {computed:#010x}")
        _, _, _, sequence, timestamp_us = HEADER.unpack_from(data)
        return sequence, timestamp_us


_ITEM = re.compile(r"(\d*)([xcbB?hHiIlLqQnNefdspP])")


def field_offsets(body: struct.Struct) -> list[tuple[int, str]]:
    """Where each value ``body.unpack`` returns lies in the whole packet: ``[(offset, code), ...]`` in unpack
    order (offset from the packet's first byte, after the header; code the item's ``struct`` letter).
    Derived from the format itself (``struct.calcsize`` of each prefix), so it cannot drift from it; the
    compiled driver (``hzd_core.native.driver``) reads its fields from these."""
    order, items = body.format[:1], body.format[1:]
    if order not in "<>!=@":
        order, items = "@", body.format
    fields, prefix = [], ""
    for count, code in _ITEM.findall(items):
        repeat = 1 if code in "sp" else int(count or 1)    # "4s" is one bytes item
        for _ in range(repeat):
            if code != "x":
                fields.append((HEADER.size + struct.calcsize(order + prefix), code))
            prefix += code if code not in "sp" else count + code
    if struct.calcsize(order + prefix) != body.size:
        raise ValueError(f"cannot follow the struct format {body.format!r}")
    return fields


def require_finite(what: str, values) -> None:
    """MalformedPacket if any value is NaN or infinite."""
    # Fast path: a finite sum means every value is finite (NaN and inf propagate); an infinite sum
    # of finite values (overflow) falls through to the exact check.
    if math.isfinite(sum(values)):
        return
    if not all(math.isfinite(value) for value in values):
        raise MalformedPacket(f"{what} packet carries non-finite values")
