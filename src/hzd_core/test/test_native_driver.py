"""The compiled packet driver (hzd_core/native/driver.c, NativeDriver) against the Python reference.

Codec parity: the same verdict class, the same q/dq to the bit and the same status/contact as the protocols'
decode_state + state_from_packet on valid and mutated datagrams; the same COMMAND bytes as encode_command.
Driver parity: one datagram sequence (reordered, duplicated, replayed, a restarted peer, foreign senders,
garbage, states that answer no command of the session, forged sequence jumps, another boot's window) played
to a Python hardware and to a NativeDriver, each on its own real loopback socket, with one fixed clock and one
session: identical states, counters and command bytes at the peer. Then PacketHardware's rules on the
NativeDriver alone.
"""

import ctypes
import errno
import math
import os
import select
import struct
import time
import zlib

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from amber_driver import protocol as amber
from amber_driver.hardware import AmberUdpHardware
from atalante_driver import protocol as atalante
from atalante_driver.hardware import AtalanteHardware
from hzd_core import framing, native
from hzd_core.atalante.model import build_model
from hzd_core.hardware import NonFiniteCommand
from hzd_core.native import NativeUnavailable, layout
from hzd_core.udp import RESYNC_AFTER, ChecksumError, MalformedPacket, TruncatedPacket

AVAILABLE, WHY_NOT = native.available()
if not AVAILABLE:
    pytest.skip(f"the compiled driver is not available: {WHY_NOT}", allow_module_level=True)

from hzd_core.native.driver import NativeDriver  # noqa: E402 (after the skip: needs nothing compiled, but pointless)

LIB = native.library()
MODEL = build_model()
ROBOTS = ("amber", "amber_torque", "atalante")
PROTOCOL_MODULES = {"amber": amber, "amber_torque": amber, "atalante": atalante}
FAST = settings(max_examples=250, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def make_hardware(robot: str, *, peer_port: int = 9, clock=time.monotonic, state_timeout: float = 0.005):
    if robot == "atalante":
        return AtalanteHardware(bridge_port=peer_port, model=MODEL, state_timeout=state_timeout, clock=clock)
    mode = amber.CommandMode.TORQUE if robot == "amber_torque" else amber.CommandMode.CURRENT
    return AmberUdpHardware(board_port=peer_port, state_timeout=state_timeout, command_mode=mode, clock=clock)


HARDWARE = {robot: make_hardware(robot) for robot in ROBOTS}        # never configured: codec references
PROTOCOLS = {robot: hardware.native_protocol() for robot, hardware in HARDWARE.items()}


# ---------------------------------------------------------------- packets
u32 = st.integers(0, 2**32 - 1)
u64 = st.integers(0, 2**64 - 1)
i32 = st.integers(-2**31, 2**31 - 1)
f32 = st.floats(width=32, allow_nan=False, allow_infinity=False)
f64 = st.floats(allow_nan=False, allow_infinity=False)


def n_of(strategy, n):
    return st.lists(strategy, min_size=n, max_size=n).map(tuple)


AMBER_STATES = st.builds(
    amber.StatePacket, sequence=u32, timestamp_us=u64, encoder_counts=n_of(i32, 4), encoder_velocity=n_of(i32, 4),
    boom_x=f32, boom_z=f32, boom_pitch_counts=i32, boom_dx=f32, boom_dz=f32, boom_dpitch=f32,
    contact_bits=st.integers(0, 3), status=st.integers(0, 0xFFFF), boot_nonce=u32, session_echo=u32,
    command_echo=u32)
ATALANTE_STATES = st.builds(
    atalante.StatePacket, sequence=u32, timestamp_us=u64, encoder_counts=n_of(i32, 12),
    joint_velocity=n_of(f32, 12), measured_current=n_of(f32, 12), drive_status=n_of(st.integers(0, 255), 12),
    base_pose=n_of(f64, 6), base_velocity=n_of(f64, 6), contact_bits=st.integers(0, 3),
    status=st.integers(0, 0xFFFF), boot_nonce=u32, session_echo=u32, command_echo=u32)
STATES = {"amber": AMBER_STATES, "amber_torque": AMBER_STATES, "atalante": ATALANTE_STATES}


def fix_crc(data: bytearray) -> bytearray:
    data[-4:] = struct.pack("<I", zlib.crc32(bytes(data[:-4])))
    return data


def with_value(robot, packet: bytes, finite_field: int, value: float) -> bytes:
    """The packet with one of its must-be-finite floats set to ``value``, its CRC fixed."""
    field = PROTOCOLS[robot].finite[finite_field]
    data = bytearray(packet)
    struct.pack_into("<f" if field.type == layout.FIELD_F32 else "<d", data, field.offset, value)
    return bytes(fix_crc(data))


@st.composite
def datagrams(draw, robot):
    """A STATE packet, valid or damaged in one of the ways the wire can damage it."""
    module = PROTOCOL_MODULES[robot]
    data = bytearray(module.encode_state(draw(STATES[robot])))
    kind = draw(st.sampled_from(("valid", "flip", "flip_fixed_crc", "truncate", "extend", "header", "command",
                                 "other_robot", "nonfinite", "contact", "random")))
    if kind in ("flip", "flip_fixed_crc"):
        for position in draw(st.lists(st.integers(0, len(data) - 1), min_size=1, max_size=4)):
            data[position] ^= draw(st.integers(1, 255))
        if kind == "flip_fixed_crc":
            fix_crc(data)
    elif kind == "truncate":
        data = data[: draw(st.integers(0, len(data) - 1))]
    elif kind == "extend":
        data += draw(st.binary(min_size=1, max_size=40))
    elif kind == "header":
        data[draw(st.integers(0, 5))] = draw(st.integers(0, 255))
        if draw(st.booleans()):
            fix_crc(data)
    elif kind == "command":
        data = bytearray(command_bytes(robot, draw(st.booleans())))
        if draw(st.booleans()):                       # a COMMAND header on a STATE-sized packet
            state = bytearray(module.encode_state(draw(STATES[robot])))
            state[5] = int(framing.PacketType.COMMAND)
            data = fix_crc(state)
    elif kind == "other_robot":
        other = atalante if module is amber else amber
        data = bytearray(other.encode_state(draw(STATES["atalante" if other is atalante else "amber"])))
    elif kind == "nonfinite":
        field = draw(st.integers(0, PROTOCOLS[robot].finite_count - 1))
        data = bytearray(with_value(robot, bytes(data), field, draw(st.sampled_from((math.nan, math.inf, -math.inf)))))
    elif kind == "contact":
        data[PROTOCOLS[robot].contact_offset] = draw(st.integers(0, 255))
        fix_crc(data)
    elif kind == "random":
        data = bytearray(draw(st.binary(max_size=400)))
    return bytes(data)


def command_bytes(robot, enable):
    module = PROTOCOL_MODULES[robot]
    if module is amber:
        return amber.encode_command(amber.CommandPacket(7, 8, amber.CommandMode.CURRENT, enable, 9, (0.0,) * 4))
    return atalante.encode_command(atalante.CommandPacket(7, 8, enable, 9, (0.0,) * 12))


# ---------------------------------------------------------------- the codec
def python_decode(robot, data):
    """(verdict, packet, RobotState) as the Python endpoint would classify the datagram."""
    try:
        packet = PROTOCOL_MODULES[robot].decode_state(data)
    except TruncatedPacket:
        return layout.TRUNCATED, None, None
    except ChecksumError:
        return layout.CHECKSUM, None, None
    except MalformedPacket:
        return layout.MALFORMED, None, None
    return layout.OK, packet, HARDWARE[robot].state_from_packet(packet, stamp=0.5)


def c_decode(robot, data):
    state = layout.State()
    verdict = LIB.hzd_decode_state(ctypes.byref(PROTOCOLS[robot]), data, len(data), 0.5, ctypes.byref(state))
    return verdict, state


def bits(values) -> bytes:
    return np.asarray(values, dtype=np.float64).tobytes()


def assert_same_decoded(robot, data):
    verdict, packet, expected = python_decode(robot, data)
    c_verdict, state = c_decode(robot, data)
    assert c_verdict == verdict
    if verdict != layout.OK:
        return
    n, name = len(expected.q), HARDWARE[robot].status_name
    assert bits(state.q[:n]) == bits(expected.q) and bits(state.dq[:n]) == bits(expected.dq)
    assert list(state.contact[:2]) == [int(c) for c in expected.contact] and list(state.contact[2:]) == [0, 0]
    assert (state.sequence, state.status, state.status_bits) == (
        expected.sequence, expected.status, expected.extra[f"{name}_status_bits"])
    assert state.peer_timestamp_us == packet.timestamp_us and state.stamp == 0.5
    assert (state.nonce, state.echo_nonce, state.echo_sequence) == (
        packet.boot_nonce, packet.session_echo, packet.command_echo)


@pytest.mark.parametrize("robot", ("amber", "atalante"))
@FAST
@given(data=st.data())
def test_decode_matches_the_python_decoder(robot, data):
    assert_same_decoded(robot, data.draw(datagrams(robot)))


@pytest.mark.parametrize("robot", ("amber", "atalante"))
def test_decode_verdicts_by_hand(robot):
    valid = _sample_state(robot)
    assert c_decode(robot, valid)[0] == layout.OK
    assert c_decode(robot, valid[:17])[0] == layout.TRUNCATED            # shorter than the header
    assert c_decode(robot, b"")[0] == layout.TRUNCATED
    assert c_decode(robot, valid[:-1])[0] == layout.TRUNCATED
    assert c_decode(robot, valid + b"\0")[0] == layout.MALFORMED
    assert c_decode(robot, b"XXXX" + valid[4:])[0] == layout.MALFORMED
    assert c_decode(robot, command_bytes(robot, True))[0] == layout.MALFORMED   # a valid COMMAND
    damaged = bytearray(valid)
    damaged[30] ^= 1
    assert c_decode(robot, bytes(damaged))[0] == layout.CHECKSUM
    for data in (valid, valid[:17], valid[:-1], valid + b"\0", bytes(damaged), command_bytes(robot, False)):
        assert_same_decoded(robot, data)


BOOT, OTHER_BOOT = 0x5EED0001, 0x0BAD0002        # the played board's boot nonce; another boot's


def _sample_state(robot, sequence=1, shift=0.0, contact=(True, False), status=0, *, boot=BOOT, session=0,
                  command=0):
    """A STATE of the played board (``boot``) answering ``command`` of ``session`` (0, 0: answering none)."""
    echoes = {"boot_nonce": boot, "session_echo": session, "command_echo": command}
    if PROTOCOL_MODULES[robot] is amber:
        return amber.encode_state(amber.StatePacket(
            sequence=sequence, timestamp_us=sequence * 1000, encoder_counts=(1000, -2000, 3000, 4000),
            encoder_velocity=(10, 20, -30, 40), boom_x=0.3 + shift, boom_z=0.85, boom_pitch_counts=200,
            boom_dx=0.4, boom_dz=-0.01, boom_dpitch=0.2, contact_bits=framing.contact_bits(*contact),
            status=status, **echoes))
    return atalante.encode_state(atalante.StatePacket(
        sequence=sequence, timestamp_us=sequence * 1000, encoder_counts=tuple(range(0, 12000, 1000)),
        joint_velocity=tuple(0.1 * i for i in range(12)), measured_current=(1.5,) * 12, drive_status=(1,) * 12,
        base_pose=(0.5 + shift, -0.01, 0.92, 0.02, -0.04, 0.1), base_velocity=(0.2, 0.0, 0.0, 0.0, 0.0, 0.01),
        contact_bits=framing.contact_bits(*contact), status=status, **echoes))


def with_sequence(data: bytes, sequence: int) -> bytes:
    """The packet renumbered (a forger's copy), its CRC fixed."""
    copy = bytearray(data)
    struct.pack_into("<I", copy, 6, sequence % 2**32)
    return bytes(fix_crc(copy))


def test_offsets_follow_the_protocol_documents():
    amber_state = framing.field_offsets(amber.STATE_BODY)
    assert amber_state[0] == (18, "i") and amber_state[8] == (50, "f") and amber_state[-5:-3] == [(74, "B"), (75, "H")]
    assert amber_state[-3:] == [(77, "I"), (81, "I"), (85, "I")]
    assert [offset for offset, _ in framing.field_offsets(amber.COMMAND_BODY)] == [18, 19, 20, 24, 28, 32, 36, 40, 44]
    atalante_state = framing.field_offsets(atalante.STATE_BODY)
    assert len(atalante_state) == 65 and atalante_state[48] == (174, "d") and atalante_state[-4] == (271, "H")
    assert framing.field_offsets(atalante.COMMAND_BODY)[3] == (24, "f")
    assert framing.field_offsets(struct.Struct("<4sBxH")) == [(18, "s"), (22, "B"), (24, "H")]
    p = PROTOCOLS["atalante"]
    assert (p.state_size, p.command_size, p.coordinates, p.joints, p.finite_count) == (289, 84, 18, 12, 36)
    assert (p.contact_offset, p.status_offset, p.mode_offset, p.setpoint_offset) == (270, 271, -1, 24)
    assert (p.nonce_offset, p.echo_nonce_offset, p.echo_sequence_offset) == (273, 277, 281)
    assert (p.session_offset, p.boot_echo_offset) == (72, 76)
    assert p.current_rate_limit == 2.0
    p = PROTOCOLS["amber"]
    assert (p.state_size, p.command_size, p.coordinates, p.joints, p.finite_count) == (93, 52, 7, 4, 5)
    assert (p.nonce_offset, p.echo_nonce_offset, p.echo_sequence_offset, p.session_offset, p.boot_echo_offset) == (
        77, 81, 85, 40, 44)
    assert (p.mode_offset, p.mode_value, p.flags_offset, p.setpoint_is_torque) == (18, 0, 19, 0)
    assert math.isinf(p.current_rate_limit)
    assert (PROTOCOLS["amber_torque"].mode_value, PROTOCOLS["amber_torque"].setpoint_is_torque) == (1, 1)


@pytest.mark.parametrize("robot", ROBOTS)
@FAST
@given(sequence=u32, timestamp_us=u64, enable=st.booleans(), state_sequence=u32, session=u32, boot_echo=u32,
       setpoints=st.lists(st.floats(-1e38, 1e38), min_size=12, max_size=12))
def test_encode_matches_the_python_encoder(robot, sequence, timestamp_us, enable, state_sequence, session, boot_echo,
                                           setpoints):
    protocol = PROTOCOLS[robot]
    joints = protocol.joints
    if PROTOCOL_MODULES[robot] is amber:
        expected = amber.encode_command(amber.CommandPacket(
            sequence, timestamp_us, amber.CommandMode(protocol.mode_value), enable, state_sequence,
            tuple(setpoints[:joints]), session, boot_echo))
    else:
        expected = atalante.encode_command(atalante.CommandPacket(
            sequence, timestamp_us, enable, state_sequence, tuple(setpoints), session, boot_echo))
    out = ctypes.create_string_buffer(protocol.command_size)
    values = (ctypes.c_double * layout.MAX_JOINTS)(*setpoints[:joints])
    size = LIB.hzd_encode_command(ctypes.byref(protocol), out, sequence, timestamp_us, int(enable), state_sequence,
                                  session, boot_echo, values)
    assert size == len(expected) and out.raw == expected


# ---------------------------------------------------------------- driver parity over real sockets
class Pair:
    """A Python hardware and a NativeDriver (of a second hardware, its own socket), one peer, one clock."""

    def __init__(self, robot, udp_socket, *, state_timeout=0.005):
        self.robot = robot
        self.module = PROTOCOL_MODULES[robot]
        self.peer, self.intruder = udp_socket(), udp_socket()
        self.time = 1000.0
        port = self.peer.getsockname()[1]
        self.python = make_hardware(robot, peer_port=port, clock=lambda: self.time, state_timeout=state_timeout)
        self.python.configure()
        self.owner = make_hardware(robot, peer_port=port, clock=lambda: self.time, state_timeout=state_timeout)
        self.owner.configure()
        self.owner.endpoint.nonce = self.python.endpoint.nonce       # one session: the same command bytes
        self.native = NativeDriver(self.owner, clock_override=self.time)
        self.targets = (self.python.local_address, self.native.local_address)
        self.commands = 0

    def close(self):
        self.python.close()
        self.native.deactivate()
        self.owner.close()

    def answer(self, sequence, **options):
        """A STATE answering the newest command both drivers sent (the same numbering: parity)."""
        return _sample_state(self.robot, sequence, session=self.python.endpoint.nonce,
                             command=self.python.endpoint.last_sent or 0, **options)

    def advance(self, seconds):
        self.time += seconds
        self.native.clock_override = self.time

    def send(self, datagrams, *, sender=None):
        sender = self.peer if sender is None else sender
        for data in datagrams:
            for target in self.targets:
                sender.sendto(data, target)
        if datagrams:
            self._settle()

    def _settle(self):
        """Loopback delivers at once unless the machine defers it: wait until both sockets have data."""
        waiting, end = {self.python.fileno(), self.native.fileno()}, time.monotonic() + 2.0
        while waiting and time.monotonic() < end:
            ready, _, _ = select.select(list(waiting), [], [], 0.1)
            waiting -= set(ready)
        time.sleep(0.002)

    def read(self):
        expected, state = self.python.read(), self.native.read()
        assert_same_state(expected, state, HARDWARE[self.robot].status_name)
        self.check_diagnostics()
        return state

    def write(self, torque):
        outcomes = []
        for hardware in (self.python, self.native):
            try:
                hardware.write(torque)
                outcomes.append(None)
            except (ValueError, OSError) as error:
                outcomes.append(type(error))
        assert outcomes[0] == outcomes[1]
        self.check_diagnostics()
        self.check_commands()
        assert bits(self.native.last_command_current) == bits(self.python.last_command_current)
        assert bits(self.native.last_command_torque) == bits(self.python.last_command_torque)
        if self.module is atalante:
            assert self.native.last_command_enabled == self.python.last_command_enabled
        return outcomes[0]

    def activate(self):
        self.python.activate()
        self.native.activate()
        self.check_diagnostics()

    def deactivate(self):
        self.python.deactivate()
        self.native.deactivate()
        self.check_diagnostics()
        self.check_commands()

    def check_diagnostics(self):
        assert self.native.diagnostics() == self.python.diagnostics()

    def check_commands(self):
        """Every COMMAND sent since the last check, byte for byte the same from both."""
        sent = self.python.diagnostics()["sent"]
        received = {self.targets[0]: [], self.targets[1]: []}
        for _ in range(2 * (sent - self.commands)):
            data, sender = self.peer.recvfrom(4096)
            received[sender].append(data)
        self.commands = sent
        assert received[self.targets[0]] == received[self.targets[1]]
        for data in received[self.targets[0]]:
            self.module.decode_command(data)       # and they are valid commands


def assert_same_state(expected, state, name):
    if expected is None:
        assert state is None
        return
    assert bits(state.q) == bits(expected.q) and bits(state.dq) == bits(expected.dq)
    assert state.contact.tolist() == expected.contact.tolist()
    assert (state.stamp, state.sequence, state.status) == (expected.stamp, expected.sequence, expected.status)
    for key in (f"{name}_time", f"{name}_status_bits"):
        assert state.extra[key] == expected.extra[key]


@pytest.fixture
def pair(request, udp_socket):
    made = []

    def make(robot, **options):
        made.append(Pair(robot, udp_socket, **options))
        return made[-1]

    yield make
    for item in made:
        item.close()


def random_torque(rng, joints, limit):
    torque = rng.uniform(-1.5, 1.5, joints) * limit      # a third of them past the clamps
    torque[rng.random(joints) < 0.1] = 0.0
    return torque


@pytest.mark.parametrize("robot", ROBOTS)
@pytest.mark.parametrize("seed", (1, 2))
def test_driver_parity_on_a_noisy_wire(pair, robot, seed):
    rng = np.random.default_rng(seed)
    rig = pair(robot)
    joints = PROTOCOLS[robot].joints
    limit = float(np.max(PROTOCOLS[robot].torque_limit[:joints]))
    rig.read()                                           # nothing yet
    rig.write(np.zeros(joints))                          # inactive: dropped
    rig.activate()
    rig.write(np.ones(joints))                           # no state yet: the watchdog disables
    sequence, history = 0, []
    for step in range(220):
        batch = []
        for _ in range(int(rng.integers(0, 4))):
            event = rng.choice(("next", "next", "next", "next", "duplicate", "old", "garbage", "truncated",
                                "bad_crc", "extended", "command", "nonfinite", "contact", "unanswered", "forged",
                                "other_boot"))
            if event in ("next", "unanswered") or not history:
                sequence += int(rng.integers(1, 3))
                options = {"shift": float(rng.normal()), "contact": tuple(rng.random(2) < 0.5),
                           "status": int(rng.integers(0, 0x400))}
                data = (_sample_state(robot, sequence, **options) if event == "unanswered"
                        else rig.answer(sequence, **options))
                history.append(data)
            elif event == "forged":                      # a copy numbered far ahead
                data = with_sequence(history[-1], sequence + int(rng.integers(2**20, 2**31)))
            elif event == "other_boot":                  # another boot's packet, answering or not
                data = _sample_state(robot, sequence + 1, boot=OTHER_BOOT)
            elif event == "duplicate":
                data = history[-1]
            elif event == "old":
                data = history[int(rng.integers(0, len(history)))]
            elif event == "garbage":
                data = rng.bytes(int(rng.integers(0, 300)))
            elif event == "truncated":
                data = history[-1][: int(rng.integers(0, len(history[-1])))]
            elif event == "bad_crc":
                damaged = bytearray(history[-1])
                damaged[int(rng.integers(0, len(damaged)))] ^= 0x10
                data = bytes(damaged)
            elif event == "extended":
                data = history[-1] + b"\0"
            elif event == "command":
                data = command_bytes(robot, True)
            elif event == "nonfinite":
                data = with_value(robot, history[-1], int(rng.integers(0, PROTOCOLS[robot].finite_count)), math.nan)
            else:
                damaged = bytearray(history[-1])
                damaged[PROTOCOLS[robot].contact_offset] = 0x84
                data = bytes(fix_crc(damaged))
            batch.append(data)
        rig.send(batch)
        if rng.random() < 0.05:
            rig.send([_sample_state(robot, sequence + 1)], sender=rig.intruder)      # a foreign sender
        rig.advance(0.001 if rng.random() < 0.9 else 0.004)                          # now and then stale
        rig.read()
        choice = rng.random()
        if choice < 0.03:
            assert rig.write(np.full(joints, np.nan)) is NonFiniteCommand
        elif choice < 0.05:
            assert rig.write(np.ones(joints + 1)) is ValueError
        else:
            rig.write(random_torque(rng, joints, limit))
        if step == 150:                                  # the rate limiter restarts on activation
            rig.deactivate()
            rig.write(np.ones(joints))
            rig.activate()
    counters = rig.native.counters()
    assert counters["received"] > 50 and counters["superseded"] > 0 and counters["dropped_out_of_order"] > 0
    assert counters["dropped_malformed"] > counters["dropped_truncated"] > 0 and counters["dropped_checksum"] > 0
    assert counters["dropped_foreign"] > 0 and counters["timeouts"] > 0 and counters["watchdog_commands"] > 1
    assert counters["nonfinite_commands"] > 0 and counters["dropped_commands_inactive"] == 2
    assert counters["dropped_stale"] > 0 and counters["resequenced"] > 0     # unanswered and forged ones


@pytest.mark.parametrize("robot", ("amber", "atalante"))
def test_driver_parity_across_restarts_replays_and_wraparound(pair, robot):
    rig = pair(robot, state_timeout=1.0)
    joints = PROTOCOLS[robot].joints
    rig.activate()
    rig.send([_sample_state(robot, s) for s in (1000, 1001, 1003, 1002)])    # 1002 is late
    rig.read()
    rig.write(np.full(joints, 5.0))
    # a replay of one old packet never resyncs, however often it comes
    rig.send([_sample_state(robot, 10)] * (RESYNC_AFTER + 10))
    rig.read()
    # a restarted peer counting up from 1: accepted on the RESYNC_AFTER-th packet, then followed
    for first in range(1, RESYNC_AFTER + 3, 13):
        rig.send([_sample_state(robot, s) for s in range(first, min(first + 13, RESYNC_AFTER + 3))])
        rig.advance(0.001)
        rig.read()
        rig.write(np.full(joints, -3.0))
    assert rig.native.counters()["resyncs"] == 1 and rig.native.read().sequence == RESYNC_AFTER + 2
    # modulo 2**32: 2**32 - 1 is newer than 2**32 - 2, 0 newer than 2**32 - 1 (a resync gets there first)
    rig.send([_sample_state(robot, s) for s in range(2**31 + 100, 2**31 + 100 + RESYNC_AFTER)])
    rig.read()
    rig.send([_sample_state(robot, s % 2**32) for s in range(2**32 - 60, 2**32 + 3)])
    rig.advance(0.001)
    state = rig.read()
    assert state.sequence == 2
    rig.write(np.full(joints, 1.0))
    rig.deactivate()


WINDOW = 60          # STATEs captured and replayed


def exchange(rig, sequence, *, extra=()):
    """One tick of a board that answers: STATE ``sequence`` (with ``extra`` datagrams first), read, write;
    the state both drivers took and whether their command enabled the drives."""
    data = rig.answer(sequence)
    rig.send([*extra, data])
    rig.advance(0.001)
    state = rig.read()
    rig.write(np.full(PROTOCOLS[rig.robot].joints, 2.0))
    return data, state, rig.native.last_command_enabled


@pytest.mark.parametrize("robot", ("amber", "atalante"))
def test_driver_parity_against_replayed_windows_and_forged_jumps(pair, robot):
    """A captured window of 60 STATEs replayed in order (this boot's, and after a restart the previous
    boot's) is never taken and drives nothing; one forged far-ahead STATE loses the real stream for at most
    one packet and disables nothing. The same verdicts, states and commands from both drivers."""
    rig = pair(robot)
    rig.activate()
    captured, sequence = [], 5000
    for _ in range(WINDOW + 80):                               # the window, then longer than ANSWER_WINDOW
        sequence += 1
        data, state, enabled = exchange(rig, sequence)
        captured.append(data)
        assert state.sequence == sequence
    window = captured[:WINDOW]
    for replayed in window:                                    # this boot's window, in order, between real ones
        sequence += 1
        _, state, enabled = exchange(rig, sequence, extra=[replayed])
        assert state.sequence == sequence and enabled
    counters = rig.native.counters()
    assert counters["resyncs"] == 0 and counters["dropped_out_of_order"] == WINDOW
    assert counters["unanswered_commands"] == 0 and counters["watchdog_commands"] == 0
    # the board restarts (another boot nonce): taken at once, because its first STATE answers us
    restarted = rig.answer(1, boot=OTHER_BOOT)
    rig.send([restarted])
    rig.advance(0.001)
    assert rig.read().sequence == 1 and rig.native.counters()["resyncs"] == 1
    rig.write(np.full(PROTOCOLS[robot].joints, 2.0))
    sequence = 1
    for replayed in window:                                    # the previous boot's window: another nonce
        sequence += 1
        data = rig.answer(sequence, boot=OTHER_BOOT)
        rig.send([replayed, data])
        rig.advance(0.001)
        assert rig.read().sequence == sequence
        rig.write(np.full(PROTOCOLS[robot].joints, 2.0))
        assert rig.native.last_command_enabled
    counters = rig.native.counters()
    assert counters["resyncs"] == 1 and counters["dropped_stale"] == WINDOW
    # one forged copy of the newest STATE numbered 2**31 - 1 ahead: taken once, then the real stream again
    forged = with_sequence(data, sequence + 2**31 - 1)
    rig.send([forged])
    rig.advance(0.001)
    assert rig.read().sequence == (sequence + 2**31 - 1) % 2**32
    rig.write(np.full(PROTOCOLS[robot].joints, 2.0))
    for _ in range(20):
        sequence += 1
        data = _sample_state(robot, sequence, boot=OTHER_BOOT, session=rig.python.endpoint.nonce,
                             command=rig.python.endpoint.last_sent)
        rig.send([data])
        rig.advance(0.001)
        assert rig.read().sequence == sequence
        rig.write(np.full(PROTOCOLS[robot].joints, 2.0))
        assert rig.native.last_command_enabled
    counters = rig.native.counters()
    assert counters["resequenced"] == 1 and counters["watchdog_commands"] == counters["unanswered_commands"] == 0


# ---------------------------------------------------------------- PacketHardware's rules on the NativeDriver
@pytest.fixture
def native_rig(udp_socket):
    """(NativeDriver, the peer's socket, robot) factory; the hardware configured, the driver inactive."""
    made = []

    def make(robot, *, state_timeout=0.005):
        peer = udp_socket()
        hardware = make_hardware(robot, peer_port=peer.getsockname()[1], state_timeout=state_timeout)
        hardware.configure()
        driver = NativeDriver(hardware, clock_override=500.0)
        made.append((driver, hardware))
        return driver, peer

    yield make
    for driver, hardware in made:
        driver.deactivate()
        hardware.close()


def give_state(driver, peer, robot, sequence, *, answering=True):
    """The played board's STATE ``sequence``, answering the driver's newest command (or none), read."""
    echo = {"session": driver.driver.session, "command": driver.driver.command_sequence} if answering else {}
    peer.sendto(_sample_state(robot, sequence, **echo), driver.local_address)
    select.select([driver.fileno()], [], [], 2.0)
    state = driver.read()
    assert state is not None and state.sequence == sequence
    return state


def next_command(peer, robot):
    data, _ = peer.recvfrom(4096)
    return PROTOCOL_MODULES[robot].decode_command(data)


def assert_nothing_sent(peer):
    peer.settimeout(0.05)
    with pytest.raises(TimeoutError):
        peer.recvfrom(4096)


@pytest.mark.parametrize("robot", ("amber", "atalante"))
def test_no_enable_before_activate_or_without_a_fresh_state(native_rig, robot):
    driver, peer = native_rig(robot)
    joints = PROTOCOLS[robot].joints
    assert driver.read() is None and driver.state_is_stale()
    driver.write(np.ones(joints))
    assert_nothing_sent(peer)
    assert driver.counters()["dropped_commands_inactive"] == 1
    driver.activate()
    opening = next_command(peer, robot)                         # activate: the session's first command
    assert not opening.enable and opening.session == driver.driver.session != 0
    driver.write(np.ones(joints))                               # no state yet
    command = next_command(peer, robot)
    assert not command.enable and driver.counters()["watchdog_commands"] == 1
    give_state(driver, peer, robot, 6, answering=False)         # fresh, but it answers no command of ours
    driver.write(np.ones(joints))
    assert not next_command(peer, robot).enable and driver.counters()["unanswered_commands"] == 1
    give_state(driver, peer, robot, 7)
    driver.write(np.ones(joints))
    command = next_command(peer, robot)
    assert command.enable and command.state_sequence == 7 and command.timestamp_us == 500_000_000
    assert (command.session, command.boot_echo) == (driver.driver.session, BOOT)
    driver.clock_override = 500.006                             # past the 5 ms state timeout
    assert driver.read().sequence == 7 and driver.counters()["timeouts"] == 1
    driver.write(np.ones(joints))
    assert not next_command(peer, robot).enable and driver.counters()["watchdog_commands"] == 2
    assert driver.diagnostics()["state_age"] == pytest.approx(0.006)
    driver.deactivate()
    command = next_command(peer, robot)
    assert not command.enable and not driver.active
    driver.write(np.ones(joints))
    assert_nothing_sent(peer)


@pytest.mark.parametrize("robot", ("amber", "atalante"))
def test_a_nonfinite_torque_is_refused_with_the_drives_disabled(native_rig, robot):
    driver, peer = native_rig(robot, state_timeout=1.0)
    joints = PROTOCOLS[robot].joints
    driver.activate()
    next_command(peer, robot)                                   # the opening command
    give_state(driver, peer, robot, 1)
    for bad in (math.nan, math.inf, -math.inf):
        torque = np.ones(joints)
        torque[-1] = bad
        with pytest.raises(NonFiniteCommand, match="drives disabled"):
            driver.write(torque)
        command = next_command(peer, robot)
        assert not command.enable
        assert all(value == 0.0 for value in getattr(command, "setpoints", getattr(command, "currents", ())))
    assert driver.counters()["nonfinite_commands"] == 3
    with pytest.raises(ValueError, match="entries"):
        driver.write(np.ones(joints - 1))
    assert_nothing_sent(peer)


def test_atalante_current_ramps_from_zero_again_after_the_watchdog(native_rig):
    driver, peer = native_rig("atalante")
    rate = PROTOCOLS["atalante"].current_rate_limit
    driver.activate()
    next_command(peer, "atalante")                              # the opening command
    give_state(driver, peer, "atalante", 1)
    big = np.full(12, 1000.0)
    driver.write(big)
    assert next_command(peer, "atalante").currents == pytest.approx((rate,) * 12)
    driver.write(big)
    assert next_command(peer, "atalante").currents == pytest.approx((2 * rate,) * 12)
    driver.clock_override = 501.0                               # stale: disabled, the limiter restarts
    driver.write(big)
    assert not next_command(peer, "atalante").enable
    give_state(driver, peer, "atalante", 2)
    driver.write(big)
    command = next_command(peer, "atalante")
    assert command.enable and command.currents == pytest.approx((rate,) * 12)


def test_amber_torque_mode_sends_the_clamped_torque(native_rig):
    driver, peer = native_rig("amber_torque", state_timeout=1.0)
    driver.activate()
    next_command(peer, "amber_torque")                          # the opening command
    give_state(driver, peer, "amber_torque", 1)
    driver.write([1000.0, -1000.0, 2.0, 0.0])
    command = next_command(peer, "amber_torque")
    limit = HARDWARE["amber"].transmission.torque_clamp
    assert command.mode is amber.CommandMode.TORQUE
    assert command.setpoints == pytest.approx((limit, -limit, 2.0, 0.0), rel=1e-6)


def test_the_driver_needs_a_configured_udp_socket(udp_socket):
    hardware = make_hardware("amber")
    with pytest.raises(RuntimeError, match="configure"):
        NativeDriver(hardware)

    class Transport:                                            # hzd_core.evaluation.network's lockstep kind
        def fileno(self):
            return -1

        def close(self):
            pass

    hardware.endpoint.use_transport(Transport())
    with pytest.raises(NativeUnavailable, match="socket"):
        NativeDriver(hardware)

    class SteadyHardware:                                       # no packets: hzd_controller's steady kind
        joint_names = coordinate_names = ()

    with pytest.raises(NativeUnavailable, match="SteadyHardware has no compiled driver"):
        NativeDriver(SteadyHardware())


def test_a_socket_error_is_reported_with_its_errno(native_rig):
    driver, _ = native_rig("amber")
    read_end, write_end = os.pipe()
    try:
        saved, driver.driver.fd = driver.driver.fd, read_end   # not a socket: recvfrom fails with ENOTSOCK
        with pytest.raises(OSError) as raised:
            driver.read()
        assert raised.value.errno == errno.ENOTSOCK
    finally:
        driver.driver.fd = saved
        os.close(read_end)
        os.close(write_end)


def test_the_clock_is_time_monotonic_unless_overridden(native_rig):
    driver, _ = native_rig("amber")
    assert driver.now() == 500.0 and driver.clock_override == 500.0
    driver.clock_override = None
    before = time.monotonic()
    now = driver.now()
    assert before <= now <= time.monotonic()
    assert isinstance(driver.pointer, ctypes.POINTER(layout.Driver)) and driver.pointer.contents.fd >= 0
