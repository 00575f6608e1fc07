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
  (duplicates and late packets), in modulo-2**32 order;
* ``dropped_stale``: it answers no recent packet of this endpoint where the stream does (below);
* ``dropped_unauthenticated``: on a keyed link, its MAC is missing or wrong.

A **keyed link** (``key``, off by default) appends to every datagram sent the first ``MAC_SIZE``
bytes of HMAC-SHA256(key, datagram) and takes only datagrams whose tag matches, before decoding: for
a link that is not a private cable, where a forger could otherwise answer as the peer.

Every packet also says who sent it and what it answers (``nonce``, ``echo_nonce``, ``echo_sequence``:
see :class:`Answering`): a sender picks a random non-zero nonce when it starts (a board at boot, a driver
per session), and echoes the nonce and the sequence of the newest packet it took from the other side.
A packet **answers** this endpoint when it echoes this endpoint's nonce and one of the last
``ANSWER_WINDOW`` sequences it sent: a replay from before (another boot, or 2 s ago) cannot. The rules:

* the first packet sets the peer's nonce; after that, a packet of the same nonce with a newer sequence
  is taken, unless the stream already answers this endpoint and the packet does not (a forged or
  captured packet with a jumped sequence: ``dropped_stale``). ``ANSWER_WINDOW`` such packets in a
  row are taken again (unanswered: nothing is enabled from them): the peer lost our packets for that
  long, and taking its state is how the two sides find each other again;
* a packet that answers this endpoint, with an older sequence but answering a newer packet than the
  one taken last, is taken too (``resequenced``): a single forged far-ahead sequence cannot make the
  endpoint drop the real stream, whose next packets answer newer packets;
* another nonce is a restart of the peer (``resyncs``) only when its packet answers this endpoint;
  otherwise it is dropped (``dropped_stale``);
* while the stream does not answer this endpoint (it sent nothing the peer took yet: a driver that
  only reads), a peer restart cannot be proven by an answer: a numbering that runs (``RESYNC_AFTER``
  consecutive strictly increasing packets) is taken instead, as a restart. Duplicates and replays of
  one old packet restart that count and are never accepted.
"""


from __future__ import annotations

import errno
import hashlib
import hmac
import secrets
import socket
from collections.abc import Callable
from dataclasses import dataclass

from hzd_core.hardware import DriverCounters

RESYNC_AFTER = 50            # consecutive out-of-order packets that mean "the peer restarted" (unanswered)
ANSWER_WINDOW = 50           # a packet answering one of our last 50 packets is fresh: 50 ms at 1 kHz, the
                             # boards' command watchdog; anything older a replay cannot be told from
MAX_DATAGRAM = 2048          # larger than any valid packet, so oversize ones are seen (and dropped)
MAX_DRAIN = 1000             # datagrams handled per poll(); bounds the time a poll can take
MAC_SIZE = 16                # bytes of HMAC-SHA256 a keyed link appends: 128 bits, as truncated HMACs go
MIN_KEY_SIZE = 16


@dataclass
class TransportCounters(DriverCounters):
    """DriverCounters plus the UDP transport's finer reasons."""

    dropped_truncated: int = 0     # subset of dropped_malformed
    resyncs: int = 0
    resequenced: int = 0           # older-numbered packets taken because they answer a newer packet of ours
    dropped_stale: int = 0         # packets that answer no recent packet of ours where the stream does
    dropped_unauthenticated: int = 0   # keyed link: MAC missing or wrong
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


def check_link_key(key: bytes | None) -> bytes | None:
    """``key`` as bytes, or None (no MAC); ValueError for a key too short to be one."""
    if key is None:
        return None
    key = bytes(key)
    if len(key) < MIN_KEY_SIZE:
        raise ValueError(f"a link key needs at least {MIN_KEY_SIZE} bytes, got {len(key)}")
    return key


def link_mac(key: bytes, datagram: bytes) -> bytes:
    """The tag a keyed link appends to ``datagram``: HMAC-SHA256 truncated to MAC_SIZE bytes."""
    return hmac.digest(key, datagram, hashlib.sha256)[:MAC_SIZE]


def random_nonce() -> int:
    """A non-zero random u32: a board's boot nonce, a driver's session (0 means "none" in an echo)."""
    return secrets.randbelow(SEQUENCE_MODULUS - 1) + 1


class Answering:
    """What the endpoint reads from every packet besides ``sequence`` (properties of the protocols'
    packet classes): ``nonce`` (the sender's), ``echo_nonce`` and ``echo_sequence`` (the nonce and the
    sequence of the newest packet the sender took from us; 0 and 0 before any)."""

    nonce: int
    echo_nonce: int
    echo_sequence: int


def sequence_newer(candidate: int, reference: int) -> bool:
    """True when ``candidate`` comes after ``reference`` in modulo-2**32 sequence order."""
    difference = (candidate - reference) % SEQUENCE_MODULUS
    return 0 < difference < SEQUENCE_MODULUS // 2


class UdpEndpoint:
    """A bound UDP socket exchanging packets with one peer address."""

    def __init__(self, *, local_host: str = "127.0.0.1", local_port: int = 0, peer_host: str = "127.0.0.1",
                 peer_port: int, decode: Callable[[bytes], object], nonce: int | None = None,
                 key: bytes | None = None):
        if not 0 < int(peer_port) < 65536:
            raise ValueError(f"peer port must be in 1..65535, got {peer_port}")
        self._local = (local_host, int(local_port))
        self.peer = (socket.gethostbyname(peer_host), int(peer_port))
        self._decode = decode
        self.key = check_link_key(key)
        self.counters = TransportCounters()
        self._socket: socket.socket | None = None
        self._fixed_nonce = nonce            # a board's boot nonce; None: a new random session per open()
        self.nonce = nonce if nonce is not None else random_nonce()
        self.last_sent: int | None = None    # sequence of the newest packet sent in this session
        self._forget_peer()

    def _forget_peer(self) -> None:
        self._peer_nonce: int | None = None
        self._last_sequence: int | None = None
        self._last_echo: int | None = None   # what the newest taken packet answered, when it answered us
        self.answered = False                # the newest taken packet answers one of our recent packets
        self._stale_in_a_row = 0             # newer but unanswering packets dropped since the last taken
        self._old_in_a_row = 0
        self._candidate: tuple[int, int] | None = None  # (nonce, sequence) of the newest "old" packet

    # ------------------------------------------------------------ lifecycle
    def open(self) -> UdpEndpoint:
        """Bind the socket; a new session (nonce, sequences, peer) unless the nonce was fixed."""
        if self._socket is None:
            if self._fixed_nonce is None:
                self.nonce = random_nonce()
            self.last_sent = None
            self._forget_peer()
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
    def send(self, datagram: bytes, sequence: int) -> bool:
        """Send one encoded packet (numbered ``sequence``) to the peer; False (and counted) if the OS
        refused it. The peer's answers to it are fresh for the next ``ANSWER_WINDOW`` packets."""
        if self._socket is None:
            raise RuntimeError("the endpoint is not open")
        self.last_sent = sequence % SEQUENCE_MODULUS
        if self.key is not None:
            datagram = datagram + link_mac(self.key, datagram)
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
        if self.key is not None:
            data = self._authenticated(data)
            if data is None:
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
        if not self._in_order(packet):
            return None
        self.counters.received += 1
        return packet

    def _authenticated(self, data: bytes) -> bytes | None:
        """The datagram without its MAC, or None (counted) when the tag is missing or wrong."""
        body, tag = data[:-MAC_SIZE], data[-MAC_SIZE:]
        if len(data) < MAC_SIZE or not hmac.compare_digest(tag, link_mac(self.key, body)):
            self.counters.dropped_unauthenticated += 1
            return None
        return body

    def answers_us(self, packet) -> bool:
        """True when ``packet`` echoes this session and one of its last ``ANSWER_WINDOW`` packets."""
        return (self.last_sent is not None and packet.echo_nonce == self.nonce
                and (self.last_sent - packet.echo_sequence) % SEQUENCE_MODULUS < ANSWER_WINDOW)

    def _in_order(self, packet) -> bool:
        """Take ``packet`` (True) or drop it, counted (False), by the rules of the module docstring."""
        fresh = self.answers_us(packet)
        same_peer = packet.nonce == self._peer_nonce
        if self._peer_nonce is None:
            return self._take(packet, fresh)
        if same_peer and sequence_newer(packet.sequence, self._last_sequence):
            if self.answered and not fresh and self._stale_in_a_row + 1 < ANSWER_WINDOW:
                self._stale_in_a_row += 1
                self.counters.dropped_stale += 1
                return False
            return self._take(packet, fresh)
        if fresh and not same_peer:
            self.counters.resyncs += 1
            return self._take(packet, fresh)
        if fresh and (not self.answered or sequence_newer(packet.echo_sequence, self._last_echo)):
            self.counters.resequenced += 1
            return self._take(packet, fresh)
        if not self.answered and self._runs_afresh(packet):
            self.counters.resyncs += 1
            return self._take(packet, fresh)
        if same_peer:
            self.counters.dropped_out_of_order += 1
        else:
            self.counters.dropped_stale += 1
        return False

    def _take(self, packet, fresh: bool) -> bool:
        self._peer_nonce, self._last_sequence = packet.nonce, packet.sequence
        self._last_echo = packet.echo_sequence if fresh else None
        self.answered = fresh
        self._old_in_a_row, self._candidate, self._stale_in_a_row = 0, None, 0
        return True

    def _runs_afresh(self, packet) -> bool:
        """The RESYNC_AFTER-th consecutive packet of one strictly increasing numbering (a restarted peer
        counts up from it; a replay or a duplicate of one packet does not)."""
        candidate = self._candidate
        if candidate is not None and candidate[0] == packet.nonce and sequence_newer(packet.sequence, candidate[1]):
            self._old_in_a_row += 1
        else:
            self._old_in_a_row = 1
        self._candidate = (packet.nonce, packet.sequence)
        return self._old_in_a_row >= RESYNC_AFTER
