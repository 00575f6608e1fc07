"""The packet codec on exact bytes: layout, round trips, and every way a packet can be wrong."""

import math
import struct
import zlib

import pytest

from amber_driver import protocol
from amber_driver.protocol import (
    ChecksumError,
    CommandMode,
    CommandPacket,
    MalformedPacket,
    StatePacket,
    TruncatedPacket,
)

STATE = StatePacket(
    sequence=0x01020304, timestamp_us=1_234_567_890, encoder_counts=(100, -200, 300000, -4),
    encoder_velocity=(5, -6, 70000, 0), boom_x=0.5, boom_z=0.875, boom_pitch_counts=-123,
    boom_dx=0.25, boom_dz=-0.125, boom_dpitch=2.0, contact_bits=protocol.CONTACT_RIGHT, status=0x0011,
    boot_nonce=0xA1B2C3D4, session_echo=0x01020304, command_echo=6,
)
COMMAND = CommandPacket(sequence=7, timestamp_us=99, mode=CommandMode.CURRENT, enable=True, state_sequence=42,
                        setpoints=(0.5, -1.25, 2.0, 0.0), session=0x01020304, boot_echo=0xA1B2C3D4)


def test_sizes_match_the_documented_layout():
    assert protocol.HEADER.size == 18
    assert protocol.STATE_SIZE == 93
    assert protocol.COMMAND_SIZE == 52


def test_state_encodes_to_the_documented_bytes():
    data = protocol.encode_state(STATE)
    assert data[0:4] == b"AMB3"
    assert data[4] == 2 and data[5] == protocol.PacketType.STATE
    assert data[6:10] == bytes([0x04, 0x03, 0x02, 0x01])          # little-endian u32 sequence
    assert struct.unpack_from("<Q", data, 10)[0] == 1_234_567_890
    assert struct.unpack_from("<4i", data, 18) == (100, -200, 300000, -4)
    assert struct.unpack_from("<4i", data, 34) == (5, -6, 70000, 0)
    assert struct.unpack_from("<2f", data, 50) == (0.5, 0.875)
    assert struct.unpack_from("<i", data, 58)[0] == -123
    assert struct.unpack_from("<3f", data, 62) == (0.25, -0.125, 2.0)
    assert data[74] == 0b01
    assert data[75:77] == b"\x11\x00"
    assert struct.unpack_from("<3I", data, 77) == (0xA1B2C3D4, 0x01020304, 6)
    assert data[89:93] == struct.pack("<I", zlib.crc32(data[:89]))


def test_command_encodes_to_the_documented_bytes():
    data = protocol.encode_command(COMMAND)
    expected_body = struct.pack("<4sBBIQBBI4fII", b"AMB3", 2, 2, 7, 99, 0, 1, 42, 0.5, -1.25, 2.0, 0.0,
                                0x01020304, 0xA1B2C3D4)
    assert data == expected_body + struct.pack("<I", zlib.crc32(expected_body))


def test_round_trips():
    assert protocol.decode_state(protocol.encode_state(STATE)) == STATE
    assert protocol.decode_command(protocol.encode_command(COMMAND)) == COMMAND
    torque_off = CommandPacket(8, 100, CommandMode.TORQUE, False, 0, (1.0, 2.0, 3.0, 4.0))
    assert protocol.decode_command(protocol.encode_command(torque_off)) == torque_off


def test_values_out_of_range_are_refused_when_encoding():
    with pytest.raises(ValueError, match="cannot encode"):
        protocol.encode_state(StatePacket(**{**STATE.__dict__, "encoder_counts": (2**31, 0, 0, 0)}))
    with pytest.raises(ValueError, match="cannot encode"):
        protocol.encode_command(CommandPacket(**{**COMMAND.__dict__, "timestamp_us": -1}))


def test_contact_bits():
    assert protocol.contact_bits(True, False) == 1 and protocol.contact_bits(False, True) == 2
    assert protocol.decode_state(protocol.encode_state(STATE)).contact == (True, False)


def _recrc(data: bytes) -> bytes:
    """Fix the CRC after tampering, so the test reaches the check behind it."""
    return data[:-4] + struct.pack("<I", zlib.crc32(data[:-4]))


@pytest.mark.parametrize("length", [0, 3, 17, 18, 50, 80, 92])
def test_truncated_state_is_refused(length):
    with pytest.raises(TruncatedPacket):
        protocol.decode_state(protocol.encode_state(STATE)[:length])


def test_oversize_packet_is_malformed_not_truncated():
    with pytest.raises(MalformedPacket) as caught:
        protocol.decode_state(protocol.encode_state(STATE) + b"\x00")
    assert not isinstance(caught.value, TruncatedPacket)


def test_every_flipped_bit_is_caught():
    data = bytearray(protocol.encode_command(COMMAND))
    for index in range(len(data)):
        for bit in range(8):
            data[index] ^= 1 << bit
            with pytest.raises(protocol.ProtocolError):
                protocol.decode_command(bytes(data))
            data[index] ^= 1 << bit


def test_checksum_mismatch_is_its_own_error():
    data = bytearray(protocol.encode_state(STATE))
    data[20] ^= 0xFF
    with pytest.raises(ChecksumError):
        protocol.decode_state(bytes(data))


@pytest.mark.parametrize(
    "offset, value, message",
    [(0, b"XMB3", "magic"), (4, b"\x01", "version"), (5, b"\x09", "type"), (5, b"\x02", "expected a STATE")],
)
def test_bad_header_fields_are_malformed(offset, value, message):
    data = bytearray(protocol.encode_state(STATE))
    data[offset:offset + len(value)] = value
    with pytest.raises(MalformedPacket, match=message):
        protocol.decode_state(_recrc(bytes(data)))


def test_state_with_nan_or_undefined_bits_is_malformed():
    nan_boom = bytearray(protocol.encode_state(STATE))
    nan_boom[50:54] = struct.pack("<f", math.nan)
    with pytest.raises(MalformedPacket, match="non-finite"):
        protocol.decode_state(_recrc(bytes(nan_boom)))
    bad_contact = bytearray(protocol.encode_state(STATE))
    bad_contact[74] = 0x04
    with pytest.raises(MalformedPacket, match="contact"):
        protocol.decode_state(_recrc(bytes(bad_contact)))


def test_command_with_bad_mode_flags_or_inf_is_malformed():
    data = protocol.encode_command(COMMAND)
    for offset, value, message in [(18, b"\x05", "mode"), (19, b"\x82", "flags"),
                                   (24, struct.pack("<f", math.inf), "non-finite")]:
        tampered = bytearray(data)
        tampered[offset:offset + len(value)] = value
        with pytest.raises(MalformedPacket, match=message):
            protocol.decode_command(_recrc(bytes(tampered)))


def test_sequence_order_wraps_around():
    assert protocol.sequence_newer(2, 1)
    assert not protocol.sequence_newer(1, 1)
    assert not protocol.sequence_newer(1, 2)
    assert protocol.sequence_newer(0, 2**32 - 1)
    assert protocol.sequence_newer(3, 2**32 - 5)
    assert not protocol.sequence_newer(2**32 - 5, 3)


def test_the_examples_in_protocol_md_are_what_the_code_sends():
    from pathlib import Path

    text = (Path(__file__).resolve().parents[1] / "PROTOCOL.md").read_text()
    examples = text.split("## Example (bytes in hex)")[1].split("\n\n")
    hex_blocks = ["".join(block.split()) for block in examples if block.startswith("    41 4d")]
    state = StatePacket(1, 1000, (11920, 47680, -23840, 35760), (119200, 0, 0, 0), 0.25, 0.85, 196, 0.5, 0.0, 0.0,
                        protocol.CONTACT_RIGHT, 0, 0xA1B2C3D4, 0x01020304, 1)
    command = CommandPacket(1, 1000, CommandMode.CURRENT, True, 1, (1.0, -0.5, 0.0, 0.25), 0x01020304, 0xA1B2C3D4)
    assert hex_blocks == [protocol.encode_state(state).hex(), protocol.encode_command(command).hex()]
