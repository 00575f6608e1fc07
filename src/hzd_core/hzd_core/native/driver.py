"""The compiled packet driver (``driver.c``) from Python: a robot's protocol as data, and a thin wrapper.

``make_protocol`` builds the ``layout.Protocol`` a driver describes its packets with (each driver's
``native_protocol()`` calls it with offsets from ``hzd_core.framing.field_offsets`` of its struct formats
and scales from its transmission). ``NativeDriver`` runs ``PacketHardware``'s rules in C over the socket a
configured Python ``PacketHardware`` opened (the Python endpoint keeps owning and closing it): ``read``,
``write``, ``activate``, ``deactivate`` and ``diagnostics`` answer as the Python hardware does, and
``pointer`` is what the compiled tick (``layout.TickContext.driver``) drives. No ROS here.
"""

from __future__ import annotations

import ctypes
import math
import os
import socket
import struct
from collections.abc import Sequence

import numpy as np

from hzd_core.hardware import NonFiniteCommand, RobotState
from hzd_core.native import layout

FIELD_TYPES = {"i": layout.FIELD_I32, "f": layout.FIELD_F32, "d": layout.FIELD_F64}
"""struct codes of the numbers a STATE's fields may be (hzd_field.type)."""


def _field(target: layout.Field, offset: int, code: str, scale: float = 1.0) -> None:
    if code not in FIELD_TYPES:
        raise ValueError(f"a state field of struct code {code!r} cannot be read (only {sorted(FIELD_TYPES)})")
    if not (math.isfinite(scale) and scale != 0.0):
        raise ValueError(f"a field's scale must be finite and non-zero, got {scale}")
    target.offset, target.type, target.scale = int(offset), FIELD_TYPES[code], float(scale)


def _fits(what: str, count: int, limit: int) -> None:
    if count > limit:
        raise ValueError(f"{count} {what} do not fit the compiled driver (at most {limit})")


def make_protocol(*, framing, state_size: int, command_size: int,
                  q: Sequence[tuple[int, str, float]], dq: Sequence[tuple[int, str, float]],
                  finite: Sequence[tuple[int, str]], contact_offset: int, feet: int,
                  status_offset: int, fault_mask: int, echoes: Sequence[int],
                  flags_offset: int, mode_offset: int, mode_value: int, state_sequence_offset: int,
                  answer: Sequence[int], setpoint_offset: int, setpoint_is_torque: bool,
                  torque_limit, torque_per_amp, max_current, current_rate_limit: float,
                  state_timeout: float) -> layout.Protocol:
    """A ``layout.Protocol`` (``hzd_protocol``): ``q``/``dq`` entries are ``(offset, struct code, scale)``
    (value = raw / scale), ``finite`` the ``(offset, code)`` of the floats that must be finite; ``echoes`` the
    offsets of a STATE's u32 boot nonce, session echo and command echo, ``answer`` those of a COMMAND's u32
    session and boot echo (``hzd_core.framing.StateEchoes``, ``CommandEchoes``); offsets from the packet's
    first byte. Per-joint arrays (``torque_limit``, ...) give the joint count. ValueError when
    the robot does not fit the compiled driver's fixed sizes."""
    protocol = layout.Protocol()
    if len(framing.magic) != 4:
        raise ValueError(f"magic must be 4 bytes, got {framing.magic!r}")
    protocol.magic[:] = list(framing.magic)
    protocol.version = int(framing.version)
    if max(state_size, command_size) > 2048:
        raise ValueError("packets larger than hzd_core.udp.MAX_DATAGRAM")
    protocol.state_size, protocol.command_size = int(state_size), int(command_size)
    if len(q) != len(dq):
        raise ValueError(f"q has {len(q)} fields, dq {len(dq)}")
    _fits("coordinates", len(q), layout.MAX_COORDINATES)
    protocol.coordinates = len(q)
    for k, (offset, code, scale) in enumerate(q):
        _field(protocol.q[k], offset, code, scale)
    for k, (offset, code, scale) in enumerate(dq):
        _field(protocol.dq[k], offset, code, scale)
    _fits("finite fields", len(finite), layout.MAX_FINITE_FIELDS)
    protocol.finite_count = len(finite)
    for k, (offset, code) in enumerate(finite):
        if code not in "fd":
            raise ValueError(f"only float fields are checked for finiteness, got code {code!r}")
        _field(protocol.finite[k], offset, code)
    _fits("feet", feet, layout.MAX_FEET)
    protocol.contact_offset, protocol.feet = int(contact_offset), int(feet)
    protocol.status_offset, protocol.fault_mask = int(status_offset), int(fault_mask)
    protocol.nonce_offset, protocol.echo_nonce_offset, protocol.echo_sequence_offset = (int(o) for o in echoes)
    protocol.session_offset, protocol.boot_echo_offset = (int(o) for o in answer)
    torque_limit, torque_per_amp, max_current = (np.asarray(a, dtype=float).reshape(-1)
                                                 for a in (torque_limit, torque_per_amp, max_current))
    joints = len(torque_limit)
    if not len(torque_per_amp) == len(max_current) == joints:
        raise ValueError("torque_limit, torque_per_amp and max_current need one entry per joint")
    _fits("joints", joints, layout.MAX_JOINTS)
    protocol.joints = joints
    protocol.flags_offset, protocol.mode_offset, protocol.mode_value = int(flags_offset), int(mode_offset), \
        int(mode_value)
    protocol.state_sequence_offset, protocol.setpoint_offset = int(state_sequence_offset), int(setpoint_offset)
    protocol.setpoint_is_torque = int(bool(setpoint_is_torque))
    protocol.torque_limit[:joints] = torque_limit.tolist()
    protocol.torque_per_amp[:joints] = torque_per_amp.tolist()
    protocol.max_current[:joints] = max_current.tolist()
    protocol.current_rate_limit = float(current_rate_limit)
    protocol.state_timeout = float(state_timeout)
    return protocol


class NativeDriver:
    """``PacketHardware.read/write`` in C over a configured Python hardware's socket.

    ``NativeDriver(hardware)``: ``hardware`` is a ``PacketHardware`` with ``native_protocol()`` (AMBER,
    Atalante) whose endpoint is open (``configure()`` first) on an OS UDP socket. Hardware without a
    compiled counterpart (the steady and simulated kinds, a lockstep transport, a robot larger than the
    fixed sizes) raises ``NativeUnavailable``: the caller runs the Python driver instead. The hardware's
    endpoint keeps owning the socket; do not read from both. ``clock_override`` (seconds) replaces the monotonic
    clock (tests); None: ``time.monotonic``'s clock.
    """

    def __init__(self, hardware, *, protocol: layout.Protocol | None = None, clock_override: float | None = None):
        from hzd_core import native

        if not callable(getattr(hardware, "native_protocol", None)) or getattr(hardware, "endpoint", None) is None:
            raise native.NativeUnavailable(f"{type(hardware).__name__} has no compiled driver (only packet "
                                           "hardware with native_protocol(): AMBER, Atalante)")
        self._lib = native.library()
        self._hardware = hardware
        self._endpoint = hardware.endpoint
        if not self._endpoint.is_open:
            raise RuntimeError("configure() the hardware before building its native driver")
        if getattr(self._endpoint, "key", None) is not None:
            raise native.NativeUnavailable("a keyed link (HMAC over every datagram): the compiled driver has no "
                                           "MAC; the Python driver runs it")
        fd = self._endpoint.fileno()
        _require_udp_socket(fd)
        try:
            self.protocol = hardware.native_protocol() if protocol is None else protocol
        except ValueError as error:                          # larger than the compiled driver's fixed sizes
            raise native.NativeUnavailable(str(error)) from None
        self.status_name = hardware.status_name
        self.joint_names = list(hardware.joint_names)
        self.coordinate_names = list(hardware.coordinate_names)
        if self.protocol.joints != len(self.joint_names) or self.protocol.coordinates != len(self.coordinate_names):
            raise ValueError("the protocol's joints/coordinates do not match the hardware's names")
        self.driver = layout.Driver()
        self.pointer = ctypes.pointer(self.driver)
        """``POINTER(layout.Driver)``: what the compiled tick drives (keep this object alive while it does)."""
        self._lib.hzd_driver_init(self.pointer, ctypes.byref(self.protocol))
        host, port = self._endpoint.peer
        address = struct.unpack("=I", socket.inet_aton(host))[0]     # network byte order, as s_addr
        # the session of the endpoint the socket belongs to: the board answers the Python driver's and this one alike
        self._lib.hzd_driver_configure(self.pointer, fd, address, socket.htons(int(port)), self._endpoint.nonce)
        self.clock_override = clock_override
        self._torque = (ctypes.c_double * layout.MAX_JOINTS)()
        self._state: RobotState | None = None

    # ------------------------------------------------------------ clock
    @property
    def clock_override(self) -> float | None:
        value = self.driver.clock_override
        return None if math.isnan(value) else value

    @clock_override.setter
    def clock_override(self, value: float | None) -> None:
        self.driver.clock_override = math.nan if value is None else float(value)

    def now(self) -> float:
        return self._lib.hzd_driver_now(self.pointer)

    # ------------------------------------------------------------ lifecycle
    def activate(self) -> None:
        """As ``PacketHardware.activate``: the disabling command at once, the session's first."""
        if not self._endpoint.is_open:
            raise RuntimeError("configure() the hardware before activate()")
        self._lib.hzd_driver_activate(self.pointer)

    def deactivate(self) -> None:
        """Sends the disabling command if active (while the socket is open)."""
        if not self._endpoint.is_open:
            self.driver.active = 0
            return
        self._lib.hzd_driver_deactivate(self.pointer)

    def close(self) -> None:
        """As ``PacketHardware.close``: the disabling command if active, then the socket closed (by the
        Python hardware, which owns it); safe to call twice."""
        self.deactivate()
        self._hardware.close()

    @property
    def active(self) -> bool:
        return bool(self.driver.active)

    @property
    def local_address(self) -> tuple[str, int]:
        return self._endpoint.local_address

    def fileno(self) -> int:
        return self._endpoint.fileno()

    # ------------------------------------------------------------ read / write
    def read(self) -> RobotState | None:
        """Drain the socket; the newest state (the same object while no packet came), or None."""
        result = self._lib.hzd_driver_read(self.pointer)
        if result < 0:
            raise self._error(result)
        if result == 1 or (self._state is None and self.driver.has_state):
            self._state = self._robot_state()
        return self._state

    def state_is_stale(self, now: float | None = None) -> bool:
        return bool(self._lib.hzd_driver_state_is_stale(self.pointer, self.now() if now is None else float(now)))

    def write(self, torque) -> None:
        """As ``PacketHardware.write``: ValueError for a wrong shape, NonFiniteCommand (drives disabled) for
        NaN/inf, dropped while inactive, the disabling command while the state is stale."""
        torque = np.asarray(torque, dtype=float).reshape(-1)
        if torque.shape != (len(self.joint_names),):
            raise ValueError(f"torque must have {len(self.joint_names)} entries ({self.joint_names}), "
                             f"got {torque.shape}")
        self._torque[: len(torque)] = torque.tolist()
        result = self._lib.hzd_driver_write(self.pointer, self._torque)
        if result == layout.ERROR_NONFINITE_COMMAND:
            raise NonFiniteCommand(f"non-finite torque command {torque.tolist()}: drives disabled")
        if result < 0:
            raise self._error(result)

    def _error(self, result: int) -> Exception:
        if result == layout.ERROR_SOCKET:
            number = self.driver.last_errno
            return OSError(number, os.strerror(number))
        if result == layout.ERROR_NOT_CONFIGURED:
            return RuntimeError("the endpoint is not open")
        return RuntimeError(f"the compiled driver returned {result}")

    def _robot_state(self) -> RobotState:
        state, n = self.driver.state, self.protocol.coordinates
        return RobotState(
            stamp=state.stamp, q=np.array(state.q[:n]), dq=np.array(state.dq[:n]),
            contact=np.array(state.contact[: self.protocol.feet], dtype=bool),
            sequence=int(state.sequence), status=int(state.status),
            extra={f"{self.status_name}_time": state.peer_timestamp_us * 1e-6,
                   f"{self.status_name}_status_bits": int(state.status_bits)},
        )

    # ------------------------------------------------------------ what the drivers record
    @property
    def last_state_sequence(self) -> int:
        return int(self.driver.state.sequence) if self.driver.has_state else 0

    @property
    def session(self) -> int:
        """As ``PacketHardware.session`` (the Python endpoint's nonce, shared)."""
        return int(self.driver.session)

    @property
    def last_command_sequence(self) -> int:
        """As ``PacketHardware.last_command_sequence``: this driver's own numbering (0: none sent yet)."""
        return int(self.driver.command_sequence) if self.driver.has_sent else 0

    @property
    def last_command_current(self) -> np.ndarray:
        return np.array(self.driver.last_current[: self.protocol.joints])

    @property
    def last_command_torque(self) -> np.ndarray:
        return np.array(self.driver.last_torque[: self.protocol.joints])

    @property
    def last_command_enabled(self) -> bool:
        return bool(self.driver.last_enabled)

    # ------------------------------------------------------------ diagnostics
    def counters(self) -> dict:
        """Every counter (``layout.DRIVER_COUNTER_NAMES``: the transport's and PacketHardware's), as ints."""
        counters = self.driver.counters
        return {name: int(getattr(counters, name)) for name in layout.DRIVER_COUNTER_NAMES}

    def diagnostics(self) -> dict:
        """The same keys, in the same order, as ``PacketHardware.diagnostics()``."""
        values = self.counters()
        values["active"] = self.active
        if self.driver.has_state:
            values["state_age"] = self.now() - self.driver.state.stamp
            values[f"{self.status_name}_status"] = int(self.driver.state.status_bits)
            values[f"{self.status_name}_sequence"] = int(self.driver.state.sequence)
        return values


def _require_udp_socket(fd: int) -> None:
    """The compiled driver calls recvfrom/sendto on ``fd``: it must be an IPv4 UDP socket (not a lockstep
    transport's stand-in); NativeUnavailable if not."""
    from hzd_core.native import NativeUnavailable

    try:
        probe = socket.socket(fileno=os.dup(fd))
    except OSError as error:
        raise NativeUnavailable(f"the endpoint's fd {fd} is not a socket the compiled driver can use: {error}") \
            from None
    try:
        if probe.family != socket.AF_INET or probe.type != socket.SOCK_DGRAM:
            raise NativeUnavailable(f"the compiled driver needs an IPv4 UDP socket, the endpoint has {probe}")
    finally:
        probe.close()
