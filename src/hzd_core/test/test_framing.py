"""The frame check's fast path (length and leading bytes compared at once) gives the same verdict as
the field-by-field check for every datagram: the same (sequence, timestamp) or the same error type."""

from __future__ import annotations

import struct

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hzd_core import framing
from hzd_core.udp import ProtocolError

BODY = struct.Struct("<4if")
FRAME = framing.Framing(b"TEST", 3, framing.PacketType)
SIZE = FRAME.size(BODY)


class FieldByFieldFraming(framing.Framing):
    """The same frame without the fast path (no prefix ever matches)."""

    def __init__(self, *args):
        super().__init__(*args)
        self._prefixes = dict.fromkeys(self._prefixes)


SLOW = FieldByFieldFraming(b"TEST", 3, framing.PacketType)


def verdict(frame, data, kind):
    try:
        return frame.check(data, kind, SIZE)
    except ProtocolError as error:
        return type(error)


def valid_packet(kind, sequence, timestamp):
    return FRAME.frame(kind, sequence, timestamp, BODY.pack(1, -2, 3, 4, 0.5))


mutation = st.one_of(
    st.tuples(st.just("flip"), st.integers(0, SIZE - 1), st.integers(1, 255)),
    st.tuples(st.just("cut"), st.integers(0, SIZE - 1), st.just(0)),
    st.tuples(st.just("extend"), st.integers(1, 8), st.integers(0, 255)),
)


@settings(max_examples=400, deadline=None)
@given(kind=st.sampled_from(list(framing.PacketType)), expected=st.sampled_from(list(framing.PacketType)),
       sequence=st.integers(0, 2**32 - 1), timestamp=st.integers(0, 2**64 - 1),
       mutations=st.lists(mutation, max_size=3))
def test_fast_path_gives_the_field_by_field_verdict(kind, expected, sequence, timestamp, mutations):
    data = bytearray(valid_packet(kind, sequence, timestamp))
    for what, a, b in mutations:
        if what == "flip" and a < len(data):
            data[a] ^= b
        elif what == "cut":
            del data[a:]
        elif what == "extend":
            data.extend([b] * a)
    data = bytes(data)
    assert verdict(FRAME, data, expected) == verdict(SLOW, data, expected)


def test_a_valid_packet_takes_the_fast_path_and_a_corrupt_one_is_refused():
    data = valid_packet(framing.PacketType.STATE, 7, 1234)
    assert FRAME.check(data, framing.PacketType.STATE, SIZE) == (7, 1234)
    corrupt = data[:-1] + bytes([data[-1] ^ 1])
    with pytest.raises(framing.ChecksumError):
        FRAME.check(corrupt, framing.PacketType.STATE, SIZE)
    with pytest.raises(framing.MalformedPacket, match="expected a COMMAND"):
        FRAME.check(data, framing.PacketType.COMMAND, SIZE)
