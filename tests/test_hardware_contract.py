"""The hardware contract, the same for every robot and for the controller that drives it.

Each case runs against AMBER's motor boards and Atalante's motor-driver bridge through their real
drivers (created by name, as the controller and the driver nodes create them), with the peer played by
hand over real UDP sockets on 127.0.0.1 (``robot_rigs``). The driver's clock is the test's, so
staleness is tested without sleeping:

* the endpoint: drains to the newest packet; drops foreign, malformed, truncated, oversize, wrong-type,
  bad-checksum, duplicate and late datagrams, each counted by reason; random bytes never raise;
* no ENABLE before a state has arrived, and none from a stale state: zero current, drives disabled;
* a control tick that finds a state older than two periods waits (bounded) for the board's next
  packet; a silent board still trips the stale limit;
* a non-finite torque is a fault (raised, drives disabled), never a silently zeroed joint;
* deactivate sends the disabling command at once, and nothing is enabled until activated again;
* a replayed old STATE, however often, is never accepted as a peer restart; while nothing answers the
  driver, a fresh, strictly increasing numbering is; once the board answers, only a STATE that answers
  this session (a restarted board's boot nonce) is;
* a captured window of 60 STATEs replayed in order from the board's address (this boot's, 2000 ticks
  later, and a previous boot's after a restart) is never taken and no enabled command is computed from
  it; one forged STATE numbered 2**31 - 1 ahead loses the real stream for at most one packet and
  disables nothing; the same through the compiled driver;
* the controller (its real control process over the same hardware) obeys the same rules end to end:
  ENABLE only from fresh states, disabled when the peer goes quiet, deactivate disables, foreign and
  malformed datagrams are counted and change nothing, a restarted peer is followed.
"""

from __future__ import annotations

import os
import random
import socket
import subprocess
import sys
import threading
import time

import numpy as np
import pytest
from robot_rigs import RIG_NAMES, Clock, rigs

from hzd_controller.loop import ControlLoop
from hzd_core.framing import HEADER
from hzd_core.hardware import NonFiniteCommand
from hzd_core.udp import ANSWER_WINDOW, RESYNC_AFTER

RIGS = dict(zip(RIG_NAMES, rigs(), strict=True))


def udp_socket(timeout: float = 1.0) -> socket.socket:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(timeout)
    return sock


@pytest.fixture(params=RIG_NAMES)
def rig(request):
    """(rig, hardware configured and active, the peer's socket, an intruder's socket, clock)."""
    rig = RIGS[request.param]
    peer, intruder, clock = udp_socket(), udp_socket(), Clock()
    hardware = rig.hardware(peer.getsockname()[1], clock)
    hardware.configure()
    hardware.activate()
    assert not command_sent(rig, peer)[0]              # activate's disabling command: the session's first
    yield rig, hardware, peer, intruder, clock
    hardware.close()
    peer.close()
    intruder.close()


def seen(driver) -> int:
    c = driver.diagnostics()
    return sum(c[name] for name in ("received", "dropped_malformed", "dropped_checksum", "dropped_out_of_order",
                                    "dropped_foreign", "dropped_stale", "dropped_unauthenticated"))


def deliver(hardware, sender, *datagrams):
    """Send datagrams to the driver and read until each was accepted or dropped (and counted); the
    state the driver holds afterwards."""
    before = seen(hardware)
    for datagram in datagrams:
        sender.sendto(datagram, hardware.local_address)
    deadline = time.monotonic() + 2.0
    while time.monotonic() < deadline:
        state = hardware.read()
        if seen(hardware) >= before + len(datagrams):
            return state
        time.sleep(0.001)
    raise AssertionError(f"only {seen(hardware) - before} of {len(datagrams)} datagrams arrived")


def command_sent(rig, peer):
    data, _ = peer.recvfrom(4096)
    return rig.read_command(data)


# ---------------------------------------------------------------- the endpoint
def test_nothing_arrived_means_no_state(rig):
    _, hardware, _, _, _ = rig
    assert hardware.read() is None
    assert hardware.counters().received == 0


def test_the_newest_of_several_states_is_taken(rig):
    rig, hardware, peer, _, _ = rig
    assert deliver(hardware, peer, rig.state(1), rig.state(2), rig.state(3)).sequence == 3
    assert hardware.counters().received == 3


def test_bad_datagrams_are_dropped_and_counted_by_reason(rig):
    rig, hardware, peer, intruder, _ = rig
    bad_crc = bytearray(rig.state(11))
    bad_crc[rig.state_size // 2] ^= 0x01
    deliver(hardware, peer,
            rig.state(10),
            rig.state(10)[: rig.state_size // 2],      # truncated
            b"",                                        # empty datagram
            b"hello, robot: not a packet",              # garbage
            os.urandom(rig.state_size),                 # random bytes of the right length
            bytes(bad_crc),                             # checksum
            rig.command(1),                             # wrong direction
            rig.state(1) + bytes(3000),                 # oversize
            rig.state(10),                              # duplicate
            rig.state(9),                               # late
            rig.state(12))
    state = deliver(hardware, intruder, rig.state(13))  # valid bytes from a foreign address
    c = hardware.counters()
    assert state.sequence == 12
    assert c.received == 2
    assert c.dropped_truncated == 2
    assert c.dropped_malformed == 6                     # truncated x2, garbage, random, wrong type, oversize
    assert c.dropped_checksum == 1
    assert c.dropped_out_of_order == 2
    assert c.dropped_foreign == 1


def test_random_bytes_never_raise_and_are_never_accepted(rig):
    rig, hardware, peer, _, _ = rig
    generator = random.Random(rig.name)
    datagrams = [bytes(generator.getrandbits(8) for _ in range(generator.randrange(0, 2 * rig.state_size)))
                 for _ in range(150)]
    # valid headers with random bodies reach the deeper checks too
    datagrams += [rig.state(1)[:18] + bytes(generator.getrandbits(8) for _ in range(rig.state_size - 18))
                  for _ in range(50)]
    deliver(hardware, peer, *datagrams)
    c = hardware.counters()
    assert c.received == 0
    assert c.dropped_malformed + c.dropped_checksum == len(datagrams)


def test_the_sequence_wraps_around(rig):
    rig, hardware, peer, _, _ = rig
    state = deliver(hardware, peer, rig.state(2**32 - 2), rig.state(2**32 - 1), rig.state(0), rig.state(1))
    assert state.sequence == 1 and hardware.counters().received == 4


# ---------------------------------------------------------------- safety
def test_no_enable_before_the_first_state(rig):
    rig, hardware, peer, _, _ = rig
    hardware.write(np.full(rig.joints, 5.0))
    enabled, setpoints = command_sent(rig, peer)
    assert not enabled and not np.any(setpoints)
    assert hardware.diagnostics()["watchdog_commands"] == 1


def test_stale_state_disables_the_drives_until_a_fresh_one_comes(rig):
    rig, hardware, peer, _, clock = rig
    deliver(hardware, peer, rig.answer(hardware, 1))
    hardware.write(np.full(rig.joints, 5.0))
    enabled, setpoints = command_sent(rig, peer)
    assert enabled and np.all(setpoints > 0)
    clock.now += 0.006                                   # the peer went silent for longer than the limit
    assert hardware.read() is not None
    for _ in range(3):
        hardware.write(np.full(rig.joints, 5.0))
        enabled, setpoints = command_sent(rig, peer)
        assert not enabled and not np.any(setpoints)
    assert hardware.diagnostics()["watchdog_commands"] == 3
    deliver(hardware, peer, rig.answer(hardware, 2))     # the peer is back: commands flow again
    hardware.write(np.full(rig.joints, 5.0))
    enabled, _ = command_sent(rig, peer)
    assert enabled


def test_a_tick_that_finds_an_old_state_waits_for_the_boards_next_packet(rig):
    rig, hardware, peer, _, clock = rig
    deliver(hardware, peer, rig.state(1))
    loop = ControlLoop(hardware, controller=None, state_wait=5.0, clock=clock)
    clock.now += 0.003                                   # three periods old: late, not yet stale
    late_packet = threading.Timer(0.05, peer.sendto, (rig.state(2), hardware.local_address))
    late_packet.start()
    state = loop.read_state()
    late_packet.join()
    assert state.sequence == 2 and state.stamp == clock.now
    assert (loop.state_waits, loop.state_waits_answered) == (1, 1)


def test_a_silent_board_still_trips_the_stale_limit_after_the_state_wait(rig):
    rig, hardware, peer, _, clock = rig
    deliver(hardware, peer, rig.state(1))
    loop = ControlLoop(hardware, controller=None, state_wait=0.02, clock=clock)
    clock.now += 0.006
    started = time.monotonic()
    state = loop.read_state()
    assert time.monotonic() - started >= 0.019           # it did wait, and no longer than it may
    assert state.sequence == 1 and (loop.state_waits, loop.state_waits_answered) == (1, 0)
    hardware.write(np.full(rig.joints, 5.0))
    enabled, setpoints = command_sent(rig, peer)
    assert not enabled and not np.any(setpoints)


def test_a_fresh_state_is_used_without_waiting(rig):
    rig, hardware, peer, _, clock = rig
    deliver(hardware, peer, rig.state(1))
    loop = ControlLoop(hardware, controller=None, state_wait=5.0, clock=clock)
    clock.now += 0.0015                                  # within two periods: the normal case
    assert loop.read_state().sequence == 1 and loop.state_waits == 0


def send_later(sock: socket.socket, datagram: bytes, address, delay: float) -> subprocess.Popen:
    """``sock.sendto(datagram, address)`` ``delay`` s from now, done by a child process given the socket
    (the same source address, so the driver takes it for its peer's)."""
    script = ("import socket, sys, time; sock = socket.socket(fileno=int(sys.argv[1])); time.sleep(float(sys.argv[2]));"
              " sock.sendto(bytes.fromhex(sys.argv[3]), (sys.argv[4], int(sys.argv[5])))")
    return subprocess.Popen([sys.executable, "-c", script, str(sock.fileno()), str(delay), datagram.hex(),
                             address[0], str(address[1])], pass_fds=(sock.fileno(),))


def compiled_tick(rig, hardware, clock, state_wait: float):
    """The compiled tick (driver, controller, no ring) over the rig's configured hardware, on its clock."""
    from hzd_controller.hardware_factory import robot_settings
    from hzd_core.control import ControllerConfig, GaitTracker
    from hzd_core.gait import Gait
    from hzd_core.native.controller import NativeController
    from hzd_core.native.driver import NativeDriver
    from hzd_core.native.tick import NativeTick

    gait = Gait.load(rig.gait_file)
    tracker = GaitTracker.from_gait(gait)
    controller = NativeController(tracker, ControllerConfig.for_tracker(tracker, **robot_settings(gait)))
    driver = NativeDriver(hardware, clock_override=clock.now)
    return driver, NativeTick(driver, controller, period=0.001, state_wait=state_wait)


@pytest.mark.parametrize("name", RIG_NAMES)
def test_the_compiled_tick_waits_for_a_late_state_as_the_python_loop_does(name):
    """The three state-wait cases above (fresh: no wait; late: waits, takes the next packet; silent: the
    wait ends and the stale limit still disables the drives) through one compiled tick each."""
    from hzd_core import native

    built, why_not = native.available()
    if not built:
        pytest.skip(f"the compiled tick cannot be built here: {why_not}")
    rig, peer, clock = RIGS[name], udp_socket(), Clock()
    hardware = rig.hardware(peer.getsockname()[1], clock)
    hardware.configure()
    try:
        for age, wait, answer, expected in ((0.0015, 5.0, False, (0, 0)), (0.003, 5.0, True, (1, 1)),
                                            (0.006, 0.02, False, (1, 0))):
            driver, tick = compiled_tick(rig, hardware, clock, state_wait=wait)
            driver.activate()
            assert not command_sent(rig, peer)[0]                        # the opening command
            peer.sendto(rig.answer(driver, 1), driver.local_address)
            assert tick() == 0 and driver.last_state_sequence == 1 and command_sent(rig, peer)[0]
            driver.clock_override = clock.now + age                      # the state is this old now
            if answer:     # from another process: the compiled tick holds this process's GIL while it waits
                late_packet = send_later(peer, rig.answer(driver, 2), driver.local_address, delay=0.05)
            started = time.monotonic()
            assert tick() == 0, tick.error_text
            if answer:
                assert late_packet.wait(10) == 0
            assert (tick.state_waits, tick.state_waits_answered) == expected, age
            enabled, setpoints = command_sent(rig, peer)
            if answer:
                assert driver.last_state_sequence == 2 and driver.driver.state.stamp == clock.now + age
                assert enabled
            elif expected[0]:                                            # silent: waited, then stale
                assert time.monotonic() - started >= 0.019
                assert driver.last_state_sequence == 1 and not enabled and not np.any(setpoints)
            else:
                assert enabled and time.monotonic() - started < 0.05        # fresh: no wait
            driver.deactivate()
            command_sent(rig, peer)                                      # the disabling command
            hardware.endpoint.close()                                    # a fresh endpoint (sequences) per case
            hardware.configure()
    finally:
        hardware.close()
        peer.close()


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_a_non_finite_torque_is_a_fault_not_a_zero(rig, bad):
    rig, hardware, peer, _, _ = rig
    deliver(hardware, peer, rig.state(1))
    torque = np.full(rig.joints, 5.0)
    torque[rig.joints // 2] = bad
    with pytest.raises(NonFiniteCommand):
        hardware.write(torque)
    enabled, setpoints = command_sent(rig, peer)
    assert not enabled and not np.any(setpoints)
    assert hardware.diagnostics()["nonfinite_commands"] == 1


def test_deactivate_disables_at_once_and_nothing_is_enabled_until_activated(rig):
    rig, hardware, peer, _, _ = rig
    deliver(hardware, peer, rig.answer(hardware, 1))
    hardware.write(np.full(rig.joints, 5.0))
    assert command_sent(rig, peer)[0]
    hardware.deactivate()
    enabled, setpoints = command_sent(rig, peer)         # sent by deactivate itself
    assert not enabled and not np.any(setpoints)
    hardware.write(np.full(rig.joints, 5.0))             # dropped while inactive: nothing is sent
    peer.settimeout(0.2)
    with pytest.raises(TimeoutError):
        peer.recvfrom(4096)
    assert hardware.diagnostics()["dropped_commands_inactive"] == 1
    hardware.activate()
    peer.settimeout(1.0)
    assert not command_sent(rig, peer)[0]                # activate's disabling command
    deliver(hardware, peer, rig.answer(hardware, 2))
    hardware.write(np.full(rig.joints, 5.0))
    assert command_sent(rig, peer)[0]


def test_a_replayed_old_state_is_never_taken_for_a_restart(rig):
    rig, hardware, peer, _, _ = rig
    deliver(hardware, peer, rig.state(1000))
    for _ in range(3 * RESYNC_AFTER):                    # one old packet, replayed again and again
        assert deliver(hardware, peer, rig.state(10)).sequence == 1000
    counters = hardware.counters()
    assert counters.resyncs == 0 and counters.dropped_out_of_order == 3 * RESYNC_AFTER


def test_an_unanswered_driver_follows_a_peer_counting_up_afresh(rig):
    rig, hardware, peer, _, _ = rig
    deliver(hardware, peer, rig.state(1000))
    for sequence in range(1, RESYNC_AFTER):
        assert deliver(hardware, peer, rig.state(sequence)).sequence == 1000
    assert deliver(hardware, peer, rig.state(RESYNC_AFTER)).sequence == RESYNC_AFTER
    assert hardware.counters().resyncs == 1


# ---------------------------------------------------------------- replays and forgeries (both drivers)
CAPTURED = 60            # STATEs in the captured window
LATER = 2000             # ticks between the capture and the replay: 2 s at 1 kHz
OTHER_BOOT = 0x0BAD0002  # the boot nonce of the board after its restart


def driver_of(kind, hardware, clock, rig, peer):
    """The Python hardware itself, or the compiled driver over it (activated: its opening command read)."""
    if kind == "python":
        return hardware
    from hzd_core import native

    built, why_not = native.available()
    if not built:
        pytest.skip(f"the compiled driver cannot be built here: {why_not}")
    from hzd_core.native.driver import NativeDriver

    driver = NativeDriver(hardware, clock_override=clock.now)
    driver.activate()
    assert not command_sent(rig, peer)[0]
    return driver


class AnsweringBoard:
    """The board played tick by tick: STATE ``sequence`` answering the driver's newest command, the driver
    reads and writes, the command it sent comes back decoded."""

    def __init__(self, rig, driver, peer, *, boot=None, sequence=0):
        from robot_rigs import BOOT

        self.rig, self.driver, self.peer = rig, driver, peer
        self.boot, self.sequence = BOOT if boot is None else boot, sequence

    def tick(self, *extra: bytes, answering: bool = True):
        """(the STATE sent, the state the driver holds after it, the command it sent)."""
        self.sequence += 1
        data = (self.rig.answer(self.driver, self.sequence, boot=self.boot) if answering
                else self.rig.state(self.sequence, boot=self.boot))
        state = deliver(self.driver, self.peer, *extra, data)
        self.driver.write(np.full(self.rig.joints, 5.0))
        command, _ = self.peer.recvfrom(4096)
        return data, state, self.rig.protocol.decode_command(command)


@pytest.mark.parametrize("kind", ("python", "compiled"))
def test_a_captured_window_replayed_in_order_drives_nothing(rig, kind):
    rig, hardware, peer, _, clock = rig
    driver = driver_of(kind, hardware, clock, rig, peer)
    board = AnsweringBoard(rig, driver, peer, sequence=10_000)
    window = [board.tick()[0] for _ in range(CAPTURED)]
    for _ in range(LATER):
        board.tick()
    real = set()

    def assert_real(state, command):
        assert state.sequence == board.sequence and state.sequence in real
        assert command.enable and command.state_sequence == board.sequence      # computed from the real one

    for burst in (window, *[window[k:k + 10] for k in range(0, CAPTURED, 10)]):   # all at once, then 10 a tick
        real.add(board.sequence + 1)
        _, state, command = board.tick(*burst)
        assert_real(state, command)
    counters = driver.diagnostics()
    assert counters["resyncs"] == 0 and counters["dropped_out_of_order"] == 2 * CAPTURED
    # the board restarts: its first STATE answers nothing yet, the next answers the command that followed
    restarted = AnsweringBoard(rig, driver, peer, boot=OTHER_BOOT)
    _, state, _ = restarted.tick(answering=False)
    assert state.sequence == board.sequence                # not taken: the stream answered, this one does not
    _, state, command = restarted.tick()
    assert state.sequence == restarted.sequence and command.enable and driver.diagnostics()["resyncs"] == 1
    board = restarted
    for _ in range(ANSWER_WINDOW):
        board.tick()
    real = set()
    for burst in (window, *[window[k:k + 10] for k in range(0, CAPTURED, 10)]):   # the previous boot's window
        real.add(board.sequence + 1)
        _, state, command = board.tick(*burst)
        assert_real(state, command)
    counters = driver.diagnostics()
    assert counters["resyncs"] == 1 and counters["dropped_stale"] == 1 + 2 * CAPTURED
    assert counters["watchdog_commands"] == counters["unanswered_commands"] == 0


def forged_copy(data: bytes, sequence: int) -> bytes:
    """``data`` renumbered ``sequence`` with its CRC fixed: what a forger on the link sends."""
    import struct
    import zlib

    copy = bytearray(data)
    struct.pack_into("<I", copy, 6, sequence % 2**32)
    copy[-4:] = struct.pack("<I", zlib.crc32(bytes(copy[:-4])))
    return bytes(copy)


@pytest.mark.parametrize("kind", ("python", "compiled"))
def test_one_forged_far_ahead_state_does_not_lose_the_real_stream(rig, kind):
    rig, hardware, peer, intruder, clock = rig
    driver = driver_of(kind, hardware, clock, rig, peer)
    board = AnsweringBoard(rig, driver, peer, sequence=500)
    for _ in range(10):
        newest, _, _ = board.tick()
    jump = board.sequence + 2**31 - 1
    # a copy of the newest STATE numbered 2**31 - 1 ahead: taken once (it is that state's copy)
    state = deliver(driver, peer, forged_copy(newest, jump))
    assert state.sequence == jump % 2**32
    driver.write(np.full(rig.joints, 5.0))
    assert command_sent(rig, peer)[0]
    # the board's next STATE still answers the command before: dropped; the one after answers the newest
    board.sequence += 1
    stale_echo = rig.state(board.sequence, session=driver.session, command=driver.last_command_sequence - 1)
    deliver(driver, peer, stale_echo)
    driver.write(np.full(rig.joints, 5.0))
    assert command_sent(rig, peer)[0]
    for _ in range(100):
        _, state, command = board.tick()
        assert state.sequence == board.sequence and command.enable and command.state_sequence == board.sequence
    # forgeries that answer nothing: another nonce, the same nonce without an echo, far ahead: never taken
    for forged in (rig.state(board.sequence + 2**31 - 1, boot=OTHER_BOOT), rig.state(board.sequence + 2**30)):
        assert deliver(driver, peer, forged).sequence == board.sequence
        _, state, command = board.tick()
        assert state.sequence == board.sequence and command.enable
    counters = driver.diagnostics()
    assert counters["resequenced"] == 1 and counters["dropped_stale"] == 2 and counters["resyncs"] == 0
    assert counters["watchdog_commands"] == counters["unanswered_commands"] == 0


@pytest.mark.parametrize("kind", ("python", "compiled"))
def test_no_enable_from_a_state_that_answers_no_command_of_this_session(rig, kind):
    rig, hardware, peer, _, clock = rig
    driver = driver_of(kind, hardware, clock, rig, peer)
    board = AnsweringBoard(rig, driver, peer)
    _, _, command = board.tick(answering=False)            # a board that has taken no command of ours yet
    assert not command.enable and driver.diagnostics()["unanswered_commands"] == 1
    _, _, command = board.tick()                            # it answers the disabling command: enabled
    assert command.enable
    other_session = rig.state(board.sequence + 1, session=driver.session ^ 1, command=driver.last_command_sequence)
    deliver(driver, peer, other_session)                   # another driver's answer: dropped, nothing changes
    assert driver.diagnostics()["dropped_stale"] == 1


LINK_KEY = bytes(range(32))


@pytest.mark.parametrize("name", RIG_NAMES)
def test_a_keyed_link_takes_only_datagrams_with_the_right_mac(name):
    """A keyed link: every COMMAND carries the HMAC tag; a STATE without it, with another key's or with a
    damaged one is dropped before decoding (counted), one with the right tag is taken. The compiled driver
    has no MAC and refuses the keyed link by name (the Python driver runs it)."""
    from hzd_core import native
    from hzd_core.udp import MAC_SIZE, link_mac

    rig, peer, clock = RIGS[name], udp_socket(), Clock()
    hardware = rig.hardware(peer.getsockname()[1], clock, link_key=LINK_KEY)
    hardware.configure()
    hardware.activate()
    try:
        data, _ = peer.recvfrom(4096)                        # activate's disabling command, tagged
        assert data[-MAC_SIZE:] == link_mac(LINK_KEY, data[:-MAC_SIZE]) and not rig.read_command(data[:-MAC_SIZE])[0]
        state = rig.answer(hardware, 1)
        damaged = state + bytes(a ^ 1 for a in link_mac(LINK_KEY, state))
        for forged in (state, state + link_mac(bytes(32), state), damaged):
            assert deliver(hardware, peer, forged) is None
        assert hardware.counters().dropped_unauthenticated == 3 and hardware.counters().received == 0
        assert deliver(hardware, peer, state + link_mac(LINK_KEY, state)).sequence == 1
        hardware.write(np.full(rig.joints, 5.0))
        data, _ = peer.recvfrom(4096)
        assert data[-MAC_SIZE:] == link_mac(LINK_KEY, data[:-MAC_SIZE]) and rig.read_command(data[:-MAC_SIZE])[0]
        if native.available()[0]:
            from hzd_core.native.driver import NativeDriver

            with pytest.raises(native.NativeUnavailable, match="keyed link"):
                NativeDriver(hardware)
    finally:
        hardware.close()
        peer.close()


# ---------------------------------------------------------------- the controller over the same hardware
class PlayedPeer:
    """The board / bridge played by a thread: STATE at ~1 kHz while ``sending``, every command kept."""

    def __init__(self, rig, driver_port: int):
        self.rig, self.driver_port = rig, driver_port
        self.socket = udp_socket(timeout=0.01)
        self.sending = threading.Event()
        self.sequence = 100_000          # well above RESYNC_AFTER: counting up afresh from 0 must resync
        self.boot = 0x5EED0001
        self.answering = (0, 0)          # (session, sequence) of the newest command taken: what STATEs echo
        self.commands: list[tuple[float, bool, np.ndarray]] = []
        self.command_sequences: list[int] = []        # each command's own header sequence, as received
        self._stop = threading.Event()
        self._threads = [threading.Thread(target=self._send, daemon=True),
                         threading.Thread(target=self._receive, daemon=True)]

    def __enter__(self):
        for thread in self._threads:
            thread.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        for thread in self._threads:
            thread.join(2.0)
        self.socket.close()

    def restart_numbering(self) -> None:
        self.sequence = 0                # as a rebooted board does: a new boot nonce, no command taken yet
        self.boot, self.answering = OTHER_BOOT, (0, 0)

    def _send(self):
        while not self._stop.is_set():
            if self.sending.is_set():
                self.sequence += 1
                session, command = self.answering
                self.socket.sendto(self.rig.state(self.sequence, boot=self.boot, session=session, command=command),
                                   ("127.0.0.1", self.driver_port))
            time.sleep(0.001)

    def _receive(self):
        while not self._stop.is_set():
            try:
                data, _ = self.socket.recvfrom(4096)
            except TimeoutError:
                continue
            enabled, setpoints = self.rig.read_command(data)
            packet = self.rig.protocol.decode_command(data)
            self.answering = (packet.session, packet.sequence)
            self.commands.append((time.monotonic(), enabled, setpoints))
            self.command_sequences.append(HEADER.unpack_from(data)[3])

    def last_sent_command(self) -> bool:
        """Whether the command the driver sent last (the highest sequence received) enabled the drives:
        by the driver's own numbering, not by when this thread got round to reading it."""
        commands, sequences = list(self.commands), self.command_sequences[: len(self.commands)]
        return commands[int(np.argmax(sequences))][1]

    def commands_since(self, moment: float):
        return [(enabled, setpoints) for at, enabled, setpoints in list(self.commands) if at >= moment]


def wait_for(condition, timeout: float, what: str):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if condition():
            return
        time.sleep(0.01)
    raise AssertionError(f"timed out waiting for {what}")


def control_process(rig, peer_port: int, driver_port: int, tick: str = "compiled"):
    from hzd_controller.hardware_factory import robot_settings
    from hzd_controller.loop_process import ControlProcess, LoopSpec
    from hzd_core.control import ControllerConfig, GaitTracker
    from hzd_core.control.config import controller_model
    from hzd_core.gait import Gait

    gait = Gait.load(rig.gait_file)
    tracker = GaitTracker.from_gait(gait)
    model, model_file = controller_model(gait, None)
    config = ControllerConfig.for_tracker(tracker, model=model, stale_timeout=0.02, **robot_settings(gait))
    return ControlProcess(LoopSpec(gait=gait, config=config, hardware=rig.name, tick=tick, hardware_options={
        "board_host": "127.0.0.1", "board_port": peer_port, "local_port": driver_port,
        "model_file": str(model_file)}))


@pytest.mark.parametrize("tick", ("compiled", "python"))
@pytest.mark.parametrize("name", RIG_NAMES)
def test_the_controller_keeps_the_contract_end_to_end(name, tick):
    from hzd_core import native

    built, why_not = native.available()
    if tick == "compiled" and not built:
        pytest.skip(f"the compiled tick cannot be built here: {why_not}")
    rig = RIGS[name]
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        probe.bind(("127.0.0.1", 0))
        driver_port = probe.getsockname()[1]
    with PlayedPeer(rig, driver_port) as peer:
        control = control_process(rig, peer.socket.getsockname()[1], driver_port, tick)
        control.start()
        try:
            assert control.snapshot()["tick"].startswith(tick), control.snapshot()["tick"]
            control.activate()
            started = time.monotonic()
            wait_for(lambda: len(peer.commands_since(started)) > 50, 10, "commands before any state")
            assert not any(enabled for enabled, _ in peer.commands_since(started)), "ENABLE without a state"

            peer.sending.set()
            wait_for(lambda: sum(e for e, _ in peer.commands_since(started)) > 100, 10, "enabled commands")

            with udp_socket() as intruder:                           # foreign and malformed datagrams
                for _ in range(20):
                    intruder.sendto(rig.state(peer.sequence + 1000), ("127.0.0.1", driver_port))
                    peer.socket.sendto(b"not a packet", ("127.0.0.1", driver_port))
            def counted() -> bool:
                driver = control.snapshot()["driver"]
                return driver["dropped_foreign"] >= 20 and driver["dropped_malformed"] >= 20
            wait_for(counted, 5, "the foreign and malformed datagrams to be counted")
            assert control.snapshot()["driver"]["nonfinite_commands"] == 0

            peer.sending.clear()                                     # the peer goes quiet
            time.sleep(0.1)                                          # 5x the 20 ms stale limit
            quiet = time.monotonic()
            wait_for(lambda: len(peer.commands_since(quiet)) > 20, 5, "commands while the peer is quiet")
            assert not any(enabled for enabled, _ in peer.commands_since(quiet)), "ENABLE from a stale state"
            assert all(not np.any(setpoints) for _, setpoints in peer.commands_since(quiet))

            peer.restart_numbering()                                 # the peer reboots and counts afresh
            peer.sending.set()
            restarted = time.monotonic()
            wait_for(lambda: any(e for e, _ in peer.commands_since(restarted)), 10, "enabled commands after restart")
            driver = control.snapshot()["driver"]
            assert driver["resyncs"] == 1, driver

            control.deactivate()
            sent = control.snapshot()["driver"]["sent"]             # the disabling command included
            time.sleep(0.2)
            assert control.snapshot()["driver"]["sent"] == sent, "commands sent while deactivated"
            assert not peer.last_sent_command(), "deactivate did not disable the drives"
        finally:
            control.stop()
        assert control.exitcode == 0, f"the control process ended with code {control.exitcode}"   # closed cleanly
        assert peer.commands and not peer.last_sent_command()          # the last word disabled the drives
