"""A UDP endpoint that exchanges packets with ONE peer, and never trusts the wire.

Shared by the robot drivers (amber_driver, atalante_driver) and their simulated hardware: the
driver receives STATE and sends COMMAND, the simulator the other way round. The packet format is
the protocol module's business: it hands a ``decode(bytes) -> packet`` function that raises the
errors below. ``poll()`` is non-blocking: it drains every datagram waiting in the socket and
returns the newest valid packet, or None. Each datagram that is not accepted is dropped and
counted, by reason:

* ``dropped_foreign``: it came from an address other than the configured peer;
* ``dropped_truncated``: shorter than its packet (also counted in ``dropped_malformed``);
* ``dropped_malformed``: bad magic/version/type/length/values (includes truncated);
* ``dropped_checksum``: CRC-32 mismatch;
* ``dropped_out_of_order``: a sequence number not newer than the last accepted one
  (duplicates and late packets), in modulo-2**32 order.

A peer that restarts begins again from a low sequence number; the endpoint accepts the new
numbering (counted in ``resyncs``) only after ``RESYNC_AFTER`` consecutive "old" packets that are
themselves strictly increasing, i.e. a fresh numbering that runs. Duplicates and replays of one old
packet (the same sequence again and again) restart that count and are never accepted.
"""


from __future__ import annotations

import errno
import socket
from collections.abc import Callable
from dataclasses import dataclass

from hzd_core.hardware import DriverCounters

RESYNC_AFTER = 50            # consecutive out-of-order packets that mean "the peer restarted"
MAX_DATAGRAM = 2048          # larger than any valid packet, so oversize ones are seen (and dropped)
MAX_DRAIN = 1000             # datagrams handled per poll(); bounds the time a poll can take


@dataclass
class TransportCounters(DriverCounters):
    """DriverCounters plus the UDP transport's finer reasons."""

    dropped_truncated: int = 0     # subset of dropped_malformed
    resyncs: int = 0
    send_errors: int = 0
    superseded: int = 0            # valid packets replaced by a newer one within the same poll()

    def as_dict(self) -> dict:
        return dict(self.__dict__)


SEQUENCE_MODULUS = 2**32


class ProtocolError(ValueError):
    """The bytes are not a valid packet."""


class MalformedPacket(ProtocolError):
    pass


class TruncatedPacket(MalformedPacket):
    pass


class ChecksumError(ProtocolError):
    pass


def free_udp_port(host: str = "127.0.0.1") -> int:
    """A UDP port the kernel just handed out on ``host``, closed again for the caller to bind (another
    process could take it first: a race tests and the demo accept, as every port-0 picker does)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        probe.bind((host, 0))
        return probe.getsockname()[1]


def sequence_newer(candidate: int, reference: int) -> bool:
    """True when ``candidate`` comes after ``reference`` in modulo-2**32 sequence order."""
    difference = (candidate - reference) % SEQUENCE_MODULUS
    return 0 < difference < SEQUENCE_MODULUS // 2


class UdpEndpoint:
    """A bound UDP socket exchanging packets with one peer address."""

    def __init__(self, *, local_host: str = "127.0.0.1", local_port: int = 0, peer_host: str = "127.0.0.1",
                 peer_port: int, decode: Callable[[bytes], object]):
        if not 0 < int(peer_port) < 65536:
            raise ValueError(f"peer port must be in 1..65535, got {peer_port}")
        self._local = (local_host, int(local_port))
        self.peer = (socket.gethostbyname(peer_host), int(peer_port))
        self._decode = decode
        self.counters = TransportCounters()
        self._socket: socket.socket | None = None
        self._last_sequence: int | None = None
        self._old_in_a_row = 0
        self._candidate_sequence: int | None = None     # newest of the "old" packets that might be a restart

    # ------------------------------------------------------------ lifecycle
    def open(self) -> UdpEndpoint:
        if self._socket is None:
            sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            try:
                sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 18)
                sock.bind(self._local)
                sock.setblocking(False)
            except OSError:
                sock.close()
                raise
            self._socket = sock
        return self

    def close(self) -> None:
        if self._socket is not None:
            self._socket.close()
            self._socket = None

    def use_transport(self, transport) -> UdpEndpoint:
        """Exchange datagrams through ``transport`` instead of an OS socket: anything with ``sendto``,
        ``recvfrom`` (raising ``BlockingIOError`` when nothing is due), ``getsockname``, ``fileno`` and
        ``close``, such as ``hzd_core.evaluation.network``'s lockstep channel. The endpoint's checks,
        sequence order and counters apply unchanged; an OS socket already open is closed first."""
        self.close()
        self._socket = transport
        return self

    @property
    def is_open(self) -> bool:
        return self._socket is not None

    @property
    def local_address(self) -> tuple[str, int]:
        if self._socket is None:
            raise RuntimeError("the endpoint is not open")
        return self._socket.getsockname()

    def fileno(self) -> int:
        """For select(): wait for traffic without busy polling."""
        if self._socket is None:
            raise RuntimeError("the endpoint is not open")
        return self._socket.fileno()

    def __enter__(self) -> UdpEndpoint:
        return self.open()

    def __exit__(self, *exc) -> None:
        self.close()

    # ------------------------------------------------------------ traffic
    def send(self, datagram: bytes) -> bool:
        """Send one encoded packet to the peer; False (and counted) if the OS refused it."""
        if self._socket is None:
            raise RuntimeError("the endpoint is not open")
        try:
            self._socket.sendto(datagram, self.peer)
        except OSError:
            # e.g. ECONNREFUSED from an earlier ICMP, or a full buffer: the next tick sends again.
            self.counters.send_errors += 1
            return False
        self.counters.sent += 1
        return True

    def poll(self):
        """Drain the socket; the newest valid packet (StatePacket/CommandPacket) or None."""
        if self._socket is None:
            raise RuntimeError("the endpoint is not open")
        newest = None
        for _ in range(MAX_DRAIN):
            try:
                data, sender = self._socket.recvfrom(MAX_DATAGRAM)
            except BlockingIOError:
                break
            except OSError as error:
                if error.errno in (errno.ECONNREFUSED, errno.ECONNRESET):
                    continue        # an ICMP error from an earlier send; not a datagram
                raise
            packet = self._accept(data, sender)
            if packet is not None:
                if newest is not None:
                    self.counters.superseded += 1
                newest = packet
        return newest

    def _accept(self, data: bytes, sender) -> object | None:
        if (sender[0], sender[1]) != self.peer:
            self.counters.dropped_foreign += 1
            return None
        try:
            packet = self._decode(data)
        except TruncatedPacket:
            self.counters.dropped_truncated += 1
            self.counters.dropped_malformed += 1
            return None
        except ChecksumError:
            self.counters.dropped_checksum += 1
            return None
        except MalformedPacket:
            self.counters.dropped_malformed += 1
            return None
        if not self._in_order(packet.sequence):
            self.counters.dropped_out_of_order += 1
            return None
        self.counters.received += 1
        return packet

    def _in_order(self, sequence: int) -> bool:
        if self._last_sequence is None or sequence_newer(sequence, self._last_sequence):
            self._last_sequence = sequence
            self._old_in_a_row, self._candidate_sequence = 0, None
            return True
        # An old number: a restarted peer counts up from it; a replay or a duplicate does not.
        if self._candidate_sequence is not None and sequence_newer(sequence, self._candidate_sequence):
            self._old_in_a_row += 1
        else:
            self._old_in_a_row = 1
        self._candidate_sequence = sequence
        if self._old_in_a_row >= RESYNC_AFTER:
            self.counters.resyncs += 1
            self._last_sequence = sequence
            self._old_in_a_row, self._candidate_sequence = 0, None
            return True
        return False
