"""The contract between the 1 kHz controller and a robot (real or simulated).

Shaped after ros2_control's hardware interfaces: a lifecycle (configure -> activate ->
deactivate), then ``read()`` / ``write()`` once per control tick. ``read`` never blocks
for long: it returns the newest state it has, with the time it was measured, and the
controller decides whether that state is too old to trust.
"""

from __future__ import annotations

import abc
from dataclasses import dataclass, field

import numpy as np


@dataclass
class RobotState:
    """One state sample. ``q``/``dq`` follow the robot model's coordinate order."""

    stamp: float                 # time.monotonic() seconds when the sample was measured/received
    q: np.ndarray                # generalized positions (n), floating-base part estimated or measured
    dq: np.ndarray               # generalized velocities (n)
    contact: np.ndarray          # per foot, True when in contact (order: the model's feet)
    sequence: int = 0            # sequence number of the sample from the hardware
    status: int = 0              # board/driver status bits, 0 = healthy
    extra: dict = field(default_factory=dict)


@dataclass
class DriverCounters:
    """What the transport saw; published on /diagnostics."""

    received: int = 0
    sent: int = 0
    dropped_malformed: int = 0
    dropped_checksum: int = 0
    dropped_out_of_order: int = 0
    dropped_foreign: int = 0
    timeouts: int = 0


class HardwareInterface(abc.ABC):
    """A robot the controller can drive. Commands are joint torques (N m, actuated order)."""

    joint_names: list[str]       # actuated joints, in command order
    coordinate_names: list[str]  # full q order

    @abc.abstractmethod
    def configure(self) -> None:
        """Open sockets/devices; no command flows yet."""

    @abc.abstractmethod
    def activate(self) -> None:
        """Start accepting commands."""

    @abc.abstractmethod
    def deactivate(self) -> None:
        """Stop commanding (the hardware holds zero torque/current)."""

    @abc.abstractmethod
    def read(self) -> RobotState | None:
        """Newest state, or None if nothing has arrived yet."""

    @abc.abstractmethod
    def write(self, torque: np.ndarray) -> None:
        """Send joint torques; ignored unless active."""

    def counters(self) -> DriverCounters:
        return DriverCounters()

    def close(self) -> None:  # noqa: B027 (optional hook: most interfaces have nothing to release)
        """Release resources; safe to call twice."""


class NonFiniteCommand(ValueError):
    """A torque command with NaN or infinite entries: refused (the drives are disabled), never zeroed silently."""


class PacketHardware(HardwareInterface):
    """The safety semantics of a robot behind a packet protocol, written once for every driver.

    A subclass supplies the endpoint (``hzd_core.udp.UdpEndpoint`` or anything with ``open``,
    ``close``, ``is_open``, ``poll``, ``counters``, ``local_address``, ``fileno``), ``state_from_packet``
    and the two ways of commanding its drives: ``_command(torque)`` (enabled, a finite torque) and
    ``_disable()`` (zero current, drives disabled). The rules, the same for every robot:

    * nothing is enabled before ``activate()`` (writes while inactive are dropped and counted);
    * **no ENABLE without a valid state**: while no state has arrived, or the newest one is older than
      ``state_timeout`` (the controller's stale-state limit), every write sends the disabling
      zero-current command instead (counted in ``watchdog_commands``);
    * **no ENABLE from a state that answers no recent command of this session** (``hzd_core.udp``: the
      board echoes its boot nonce and the session and sequence of the newest command it applied): a
      replayed or forged STATE, or one from before the board took this session's first command, gets
      the disabling command (counted in ``unanswered_commands``). ``activate()`` sends one disabling
      command at once, so the board has a command of this session to answer from its next STATE on;
    * a non-finite torque is a fault: the drives are disabled and :class:`NonFiniteCommand` is raised,
      so the control loop reports it and the controller damps (counted in ``nonfinite_commands``);
    * ``deactivate()`` sends the disabling command at once; ``close()`` deactivates first.

    ``read()`` never blocks: it returns the newest state (unchanged, same stamp, when no packet came)
    and counts one ``timeout`` per read past ``state_timeout``. Which packets are taken (order, peer
    restarts, replays, forged sequence jumps) is the endpoint's business (``hzd_core.udp``).
    """

    status_name = "peer"       # how diagnostics name the peer ("board", "bridge")

    def __init__(self, *, endpoint, coordinate_names, joint_names, state_timeout: float, clock):
        if not (state_timeout > 0 and state_timeout < float("inf")):
            raise ValueError(f"state_timeout must be positive and finite, got {state_timeout}")
        self.coordinate_names = list(coordinate_names)
        self.joint_names = list(joint_names)
        self.state_timeout = float(state_timeout)
        self._endpoint = endpoint
        self._clock = clock
        self._active = False
        self._last_state: RobotState | None = None
        self._last_state_nonce = 0          # the boot nonce of the newest state (its COMMANDs echo it)
        self._last_state_answered = False   # the newest state answers a recent command of this session
        self.dropped_commands_inactive = 0
        self.nonfinite_commands = 0
        self.watchdog_commands = 0
        self.unanswered_commands = 0

    # ------------------------------------------------------------ what a driver supplies
    @abc.abstractmethod
    def state_from_packet(self, packet, *, stamp: float) -> RobotState:
        """The robot state a STATE packet carries, stamped ``stamp`` (the controller's clock)."""

    @abc.abstractmethod
    def _command(self, torque: np.ndarray) -> None:
        """Send one enabled command for this finite joint torque (actuated order, N m)."""

    @abc.abstractmethod
    def _disable(self) -> None:
        """Send one disabling zero-current command."""

    def _on_activate(self) -> None:  # noqa: B027 (optional hook)
        """Reset per-activation state (e.g. a rate limiter)."""

    # ------------------------------------------------------------ lifecycle
    def configure(self) -> None:
        self._endpoint.open()

    def activate(self) -> None:
        if not self._endpoint.is_open:
            raise RuntimeError("configure() the hardware before activate()")
        self._on_activate()
        self._active = True
        self._disable()                  # this session's first command: what the board's STATEs answer

    def deactivate(self) -> None:
        if self._active and self._endpoint.is_open:
            self._disable()
        self._active = False

    def close(self) -> None:
        self.deactivate()
        self._endpoint.close()

    @property
    def active(self) -> bool:
        return self._active

    @property
    def endpoint(self):
        """The endpoint the packets go through (``hzd_core.udp.UdpEndpoint``: its counters, or
        ``use_transport`` to run the driver over something other than a socket)."""
        return self._endpoint

    @property
    def local_address(self) -> tuple[str, int]:
        """Where the peer must send its STATE packets (known after configure)."""
        return self._endpoint.local_address

    def fileno(self) -> int:
        """For select(): wait for the next STATE packet without busy polling."""
        return self._endpoint.fileno()

    # ------------------------------------------------------------ read
    def read(self) -> RobotState | None:
        packet = self._endpoint.poll()
        now = self._clock()
        if packet is not None:
            self._last_state = self.state_from_packet(packet, stamp=now)
            self._last_state_nonce = packet.nonce
            self._last_state_answered = self._endpoint.answered
        elif self._last_state is not None and self.state_is_stale(now):
            self._endpoint.counters.timeouts += 1
        return self._last_state

    def state_is_stale(self, now: float | None = None) -> bool:
        """True while no state has arrived or the newest is older than ``state_timeout``."""
        now = self._clock() if now is None else now
        return self._last_state is None or now - self._last_state.stamp > self.state_timeout

    # ------------------------------------------------------------ write
    def write(self, torque: np.ndarray) -> None:
        torque = np.asarray(torque, dtype=float).reshape(-1)
        if torque.shape != (len(self.joint_names),):
            raise ValueError(f"torque must have {len(self.joint_names)} entries ({self.joint_names}), "
                             f"got {torque.shape}")
        if not self._active:
            self.dropped_commands_inactive += 1
            return
        if not np.isfinite(torque).all():
            self.nonfinite_commands += 1
            self._disable()
            raise NonFiniteCommand(f"non-finite torque command {torque.tolist()}: drives disabled")
        stale = self.state_is_stale()
        if stale or not self._last_state_answered:
            if stale:
                self.watchdog_commands += 1
            else:
                self.unanswered_commands += 1
            self._disable()
            self._on_activate()          # e.g. current ramps up again from zero once state returns
            return
        self._command(torque)

    @property
    def last_state_sequence(self) -> int:
        return self._last_state.sequence if self._last_state is not None else 0

    @property
    def session(self) -> int:
        """This session's nonce: what a board's STATEs echo once they answer this driver."""
        return self._endpoint.nonce

    @property
    def last_command_sequence(self) -> int:
        """The sequence of the newest command sent in this session (0: none yet)."""
        return self._endpoint.last_sent or 0

    def _answer(self) -> dict:
        """The answering fields of the next COMMAND (``hzd_core.framing.CommandEchoes``): this session,
        and the boot nonce and sequence of the newest state, the one the command is computed from."""
        return {"session": self._endpoint.nonce, "boot_echo": self._last_state_nonce,
                "state_sequence": self.last_state_sequence}

    # ------------------------------------------------------------ diagnostics
    def counters(self):
        return self._endpoint.counters

    def diagnostics(self) -> dict:
        """Every counter and the driver's own drop reasons, as plain numbers."""
        values = self.counters().as_dict()
        values["dropped_commands_inactive"] = self.dropped_commands_inactive
        values["nonfinite_commands"] = self.nonfinite_commands
        values["watchdog_commands"] = self.watchdog_commands
        values["unanswered_commands"] = self.unanswered_commands
        values["active"] = self._active
        if self._last_state is not None:
            values["state_age"] = self._clock() - self._last_state.stamp
            bits = self._last_state.extra.get(f"{self.status_name}_status_bits", self._last_state.status)
            values[f"{self.status_name}_status"] = int(bits)
            values[f"{self.status_name}_sequence"] = int(self._last_state.sequence)
        return values


# ---------------------------------------------------------------- hardware by name (plugins)
HARDWARE_GROUP = "hzd_hardware"
"""The entry-point group a package registers its hardware in (ros2_control's plugin idea):
``setup.py``: ``entry_points={"hzd_hardware": ["amber_udp = amber_driver.hardware:create"]}``.
The entry point is a function ``create(settings: HardwareSettings) -> HardwareInterface``."""


@dataclass(frozen=True)
class HardwareSettings:
    """What a controller or a driver node tells any hardware it creates; each plugin reads what it needs."""

    peer_host: str = "127.0.0.1"        # the board / bridge
    peer_port: int | None = None        # None: the plugin's default port
    local_host: str = "127.0.0.1"
    local_port: int = 0                 # where the peer's STATE packets come to (0: any free port)
    state_timeout: float | None = None  # the stale-state limit; None: the plugin's default
    model_file: str | None = None       # the robot model to drive with (None: the packaged one)
    gait: object = None                 # hzd_core.gait.Gait the controller walks (wearer, posture), if any
    subject: str = ""                   # a wearer "HEIGHT,MASS[,THIGH,SHANK]" when there is no gait
    link_key: bytes | None = None       # a keyed link's key (hzd_core.udp: HMAC on every datagram); None: none


def hardware_names() -> tuple[str, ...]:
    """Every hardware an installed package registers, sorted."""
    return tuple(sorted({entry.name for entry in _hardware_entry_points()}))


def create_hardware(name: str, settings: HardwareSettings | None = None) -> HardwareInterface:
    """The hardware registered as ``name``, created from ``settings``; ValueError names the choices."""
    for entry in _hardware_entry_points():
        if entry.name == name:
            return entry.load()(settings or HardwareSettings())
    raise ValueError(f"unknown hardware {name!r}; installed: {list(hardware_names())} "
                     f"(packages register hardware in the {HARDWARE_GROUP!r} entry-point group)")


def _hardware_entry_points():
    from importlib.metadata import entry_points

    return entry_points(group=HARDWARE_GROUP)
