"""The bridge protocol codec, on exact bytes."""

import math
import struct
import zlib
from pathlib import Path

import numpy as np
import pytest

from atalante_driver import protocol

CURRENTS = tuple(float(i) - 5.5 for i in range(12))


def command(**changes) -> protocol.CommandPacket:
    fields = dict(sequence=7, timestamp_us=123456789, enable=True, state_sequence=41, currents=CURRENTS,
                  session=0x01020304, boot_echo=0xA1B2C3D4)
    fields.update(changes)
    return protocol.CommandPacket(**fields)


def state(**changes) -> protocol.StatePacket:
    fields = dict(
        sequence=99, timestamp_us=2_000_000, encoder_counts=tuple(range(-6, 6)),
        joint_velocity=tuple(0.25 * i for i in range(12)), measured_current=tuple(-0.5 * i for i in range(12)),
        drive_status=(1,) * 11 + (3,), base_pose=(1.0, -0.02, 0.93, 0.01, -0.03, 0.2),
        base_velocity=(0.3, 0.0, -0.01, 0.0, 0.05, 0.0), contact_bits=protocol.contact_bits(True, False), status=0,
        boot_nonce=0xA1B2C3D4, session_echo=0x01020304, command_echo=6,
    )
    fields.update(changes)
    return protocol.StatePacket(**fields)


def test_sizes_match_the_documented_layout():
    assert protocol.HEADER.size == 18
    assert protocol.COMMAND_SIZE == 84
    assert protocol.STATE_SIZE == 289


def test_command_bytes_at_documented_offsets():
    data = protocol.encode_command(command())
    assert len(data) == 84
    assert data[0:4] == b"ATL1" and data[4] == 2 and data[5] == 2
    assert struct.unpack_from("<I", data, 6)[0] == 7
    assert struct.unpack_from("<Q", data, 10)[0] == 123456789
    assert data[18] == 0x01 and data[19] == 0                      # ENABLE, reserved
    assert struct.unpack_from("<I", data, 20)[0] == 41
    assert struct.unpack_from("<12f", data, 24) == CURRENTS
    assert struct.unpack_from("<2I", data, 72) == (0x01020304, 0xA1B2C3D4)        # session, boot echo
    assert struct.unpack_from("<I", data, 80)[0] == zlib.crc32(data[:80])


def test_state_bytes_at_documented_offsets():
    packet = state()
    data = protocol.encode_state(packet)
    assert len(data) == 289
    assert data[5] == 1
    assert struct.unpack_from("<12i", data, 18) == packet.encoder_counts
    assert struct.unpack_from("<12f", data, 66) == packet.joint_velocity
    assert struct.unpack_from("<12f", data, 114) == packet.measured_current
    assert tuple(data[162:174]) == packet.drive_status
    assert struct.unpack_from("<6d", data, 174) == packet.base_pose
    assert struct.unpack_from("<6d", data, 222) == packet.base_velocity
    assert data[270] == 0x01
    assert struct.unpack_from("<H", data, 271)[0] == 0
    assert struct.unpack_from("<3I", data, 273) == (0xA1B2C3D4, 0x01020304, 6)    # boot nonce, echoes
    assert struct.unpack_from("<I", data, 285)[0] == zlib.crc32(data[:285])


def test_round_trips():
    assert protocol.decode_command(protocol.encode_command(command(enable=False))) == command(enable=False)
    decoded = protocol.decode_state(protocol.encode_state(state()))
    assert decoded == state()
    assert decoded.contact == (True, False)


def test_sequence_wraps_in_the_header():
    data = protocol.encode_command(command(sequence=2**32 + 5))
    assert protocol.decode_command(data).sequence == 5
    assert protocol.sequence_newer(2, 2**32 - 3)
    assert not protocol.sequence_newer(2**32 - 3, 2)
    assert not protocol.sequence_newer(5, 5)


def with_crc(payload: bytes) -> bytes:
    return payload + struct.pack("<I", zlib.crc32(payload))


def test_decoding_errors_say_what_is_wrong():
    good = protocol.encode_command(command())
    body = good[:-4]
    cases = [
        (good[:10], protocol.TruncatedPacket, "shorter than"),
        (good[:60], protocol.TruncatedPacket, "expected 84"),
        (good + b"\x00", protocol.MalformedPacket, "expected 84"),
        (with_crc(b"XXXX" + body[4:]), protocol.MalformedPacket, "magic"),
        (with_crc(body[:4] + b"\x01" + body[5:]), protocol.MalformedPacket, "version"),
        (with_crc(body[:5] + b"\x09" + body[6:]), protocol.MalformedPacket, "unknown packet type"),
        (with_crc(body[:18] + b"\x03" + body[19:]), protocol.MalformedPacket, "undefined bits"),
        (with_crc(body[:19] + b"\x01" + body[20:]), protocol.MalformedPacket, "reserved"),
        (with_crc(body[:24] + struct.pack("<f", float("nan")) + body[28:]), protocol.MalformedPacket, "non-finite"),
        (body + b"\x00\x00\x00\x00", protocol.ChecksumError, "crc32"),
        (protocol.encode_state(state()), protocol.MalformedPacket, "expected a COMMAND"),
    ]
    for data, error, message in cases:
        with pytest.raises(error, match=message):
            protocol.decode_command(data)


def test_state_with_undefined_contact_bits_or_nan_is_refused():
    with pytest.raises(protocol.MalformedPacket, match="contact"):
        protocol.decode_state(protocol.encode_state(state(contact_bits=0x04)))
    with pytest.raises(protocol.MalformedPacket, match="non-finite"):
        protocol.decode_state(protocol.encode_state(state(base_pose=(0.0, 0.0, float("inf"), 0.0, 0.0, 0.0))))


def test_encoders_refuse_wrong_joint_counts():
    with pytest.raises(ValueError, match="12"):
        protocol.encode_command(command(currents=(0.0,) * 11))
    with pytest.raises(ValueError, match="12"):
        protocol.encode_state(state(encoder_counts=(0,) * 13))


def test_huge_but_finite_values_are_not_mistaken_for_non_finite():
    # their sum overflows to inf; each value is finite, so the packet is valid
    packet = state(base_pose=(1e308, 1e308, 0.9, 0.0, 0.0, 0.0))
    assert protocol.decode_state(protocol.encode_state(packet)).base_pose[0] == 1e308


PROTOCOL_MD = Path(__file__).resolve().parents[1] / "PROTOCOL.md"


def test_the_examples_in_protocol_md_are_what_the_code_sends():
    text = PROTOCOL_MD.read_text()
    examples = text.split("## Example (bytes in hex)")[1].split("\n\n")
    hex_blocks = ["".join(block.split()) for block in examples if block.startswith("    41 54")]
    counts = (-4172, 0, 0, 8344, -4172, 0) * 2           # round(angle * 524288 / 2 pi) of the standing posture
    assert counts[:4] == tuple(round(a * 524288 / (2 * math.pi)) for a in (-0.05, 0.0, 0.0, 0.1))
    standing = protocol.StatePacket(1, 1000, counts, (0.0,) * 12, (0.5,) * 12, (1,) * 12,
                                    (0.0, 0.0, 0.93, 0.0, 0.0, 0.0), (0.0,) * 6, 3, 0, 0xA1B2C3D4, 0x01020304, 1)
    command = protocol.CommandPacket(1, 1000, True, 1, (1.0, -0.5) + (0.0,) * 10, 0x01020304, 0xA1B2C3D4)
    assert hex_blocks == [protocol.encode_state(standing).hex(), protocol.encode_command(command).hex()]


def test_the_unit_table_in_protocol_md_follows_the_model():
    from hzd_core.atalante.model import build_model

    model = build_model()
    rows = [line for line in PROTOCOL_MD.read_text().splitlines() if line.startswith("| hip_") or
            line.startswith("| knee") or line.startswith("| ankle_")]
    documented = {cells[0]: [float(value) for value in cells[1:]]
                  for cells in ([cell.strip() for cell in row.strip("|").split("|")] for row in rows)}
    assert set(documented) == set(model.parameters["joint_types"])
    for actuator in model.actuators[:6]:
        joint_type = actuator.joint.split("_", 1)[1]
        expected = [actuator.gear_ratio, actuator.torque_constant, actuator.torque_per_amp, actuator.max_current,
                    actuator.torque, actuator.torque / actuator.torque_per_amp]
        np.testing.assert_allclose(documented[joint_type], expected, rtol=0, atol=0.006, err_msg=joint_type)
