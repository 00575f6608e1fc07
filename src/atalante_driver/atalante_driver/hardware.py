"""AtalanteHardware: the exoskeleton's motor-driver bridge as a ``hzd_core.hardware.HardwareInterface``.

The robot behind the bridge is the gait's: the exoskeleton (with the gait's wearer), or a flat-foot robot file's
biped on the same protocol, its drives' numbers from its derived parameter file (docs/robots.md).

No ROS here: the controller runs this class in its own process and calls ``read()`` /
``write()`` every 1 kHz tick (ros2_control style).

``read()`` never blocks: it drains the socket and turns the newest STATE packet into a
``RobotState`` in the model's coordinates ``q = (x, y, z, roll, pitch, yaw, 12 joints)``:
the base part is the bridge's state estimate, the joints come from the encoders; ``contact``
is ``[right, left]``; ``stamp`` is ``time.monotonic()`` at reception; ``status`` holds only the
bridge's FAULT bits (0 = healthy; a controller damps on non-zero); ``extra`` carries
``bridge_time`` (s), ``bridge_status_bits`` (all bits), ``measured_current`` (A), ``drive_status``.
Lifecycle, staleness, the state watchdog (no ENABLE without a fresh state; the rate limiter
restarts from zero, so current ramps up again once state returns), the refusal of non-finite
commands and the counters are ``hzd_core.hardware.PacketHardware``'s, the same for every robot.
What is Atalante's: an enabled command turns joint torques into motor currents (torque clamp,
divide by gear ratio * torque constant, current clamp, then a per-tick rate limit of at most
``current_rate_limit`` A of change per write) and sends one COMMAND. The bridge has its own
watchdog (no command for ``command_watchdog`` -> zero current).
"""

from __future__ import annotations

import time

import numpy as np

from atalante_driver import protocol
from atalante_driver.transmission import Transmission
from hzd_core import robots
from hzd_core.atalante.model import build_model
from hzd_core.flat_foot.model import FlatFootModel
from hzd_core.flat_foot.robot import flat_foot_model
from hzd_core.hardware import HardwareSettings, PacketHardware, RobotState
from hzd_core.udp import UdpEndpoint

DEFAULT_BRIDGE_PORT = 26000


class AtalanteHardware(PacketHardware):
    """The motor-driver bridge over UDP. Options are keyword-only; nothing opens before ``configure``."""

    status_name = "bridge"

    def __init__(self, *, bridge_host: str = "127.0.0.1", bridge_port: int = DEFAULT_BRIDGE_PORT,
                 local_host: str = "127.0.0.1", local_port: int = 0, model: FlatFootModel | None = None,
                 state_timeout: float | None = None, clock=time.monotonic, link_key: bytes | None = None):
        self.model = build_model() if model is None else model
        drivers = self.model.parameters["drivers"]
        super().__init__(
            endpoint=UdpEndpoint(local_host=local_host, local_port=local_port, peer_host=bridge_host,
                                 peer_port=bridge_port, decode=protocol.decode_state, key=link_key),
            coordinate_names=self.model.coordinates, joint_names=self.model.actuated,
            state_timeout=float(drivers["state_watchdog"] if state_timeout is None else state_timeout), clock=clock,
        )
        self.transmission = Transmission.from_model(self.model)
        self._command_sequence = 0
        self.last_command_current = np.zeros(protocol.NUM_JOINTS)
        self.last_command_enabled = False

    # ------------------------------------------------------------ read
    def state_from_packet(self, packet: protocol.StatePacket, *, stamp: float) -> RobotState:
        joints = self.transmission.counts_to_angle(packet.encoder_counts)
        return RobotState(
            stamp=stamp,
            q=np.concatenate((packet.base_pose, joints)),
            dq=np.concatenate((packet.base_velocity, packet.joint_velocity)),
            contact=np.array(packet.contact, dtype=bool),
            sequence=packet.sequence, status=packet.status & protocol.FAULT_MASK,
            extra={"bridge_time": packet.timestamp_us * 1e-6, "bridge_status_bits": packet.status,
                   "measured_current": np.array(packet.measured_current),
                   "drive_status": np.array(packet.drive_status, dtype=np.uint8)},
        )

    # ------------------------------------------------------------ write
    def _on_activate(self) -> None:
        self.last_command_current = np.zeros(protocol.NUM_JOINTS)     # the rate limiter starts from zero

    def _command(self, torque: np.ndarray) -> None:
        target = self.transmission.torque_to_current(torque)
        self._send(self.transmission.rate_limit(self.last_command_current, target), enable=True)

    def _disable(self) -> None:
        self._send(np.zeros(protocol.NUM_JOINTS), enable=False)

    def _send(self, current: np.ndarray, *, enable: bool) -> None:
        self._command_sequence = (self._command_sequence + 1) % protocol.SEQUENCE_MODULUS
        packet = protocol.CommandPacket(
            sequence=self._command_sequence, timestamp_us=int(self._clock() * 1e6), enable=enable,
            currents=tuple(current.tolist()), **self._answer(),
        )
        # The limiter follows what was decided, sent or not: a refused send must not let the next jump.
        self.last_command_current = np.asarray(current, dtype=float)
        self.last_command_enabled = enable
        self._endpoint.send(protocol.encode_command(packet), packet.sequence)

    @property
    def last_command_torque(self) -> np.ndarray:
        """The joint torque the last command asks of the drives (N m)."""
        return self.transmission.current_to_torque(self.last_command_current)

    # ------------------------------------------------------------ the compiled driver
    def native_protocol(self):
        """This bridge's packets and transmission as ``hzd_core.native.layout.Protocol`` (for
        ``hzd_core.native.driver.NativeDriver``): offsets from the protocol's struct formats, scales from
        the transmission."""
        from hzd_core.native.driver import make_protocol

        n = protocol.NUM_JOINTS
        state = protocol.field_offsets(protocol.STATE_BODY)     # in decode_state's order
        counts, velocity, current = state[0:n], state[n:2 * n], state[2 * n:3 * n]
        pose, base_velocity = state[4 * n:4 * n + 6], state[4 * n + 6:4 * n + 12]
        contact, status, *echoes = state[4 * n + 12:]
        flags, _reserved, state_sequence, *currents, session, boot_echo = protocol.field_offsets(protocol.COMMAND_BODY)
        t = self.transmission
        return make_protocol(
            framing=protocol.FRAMING, state_size=protocol.STATE_SIZE, command_size=protocol.COMMAND_SIZE,
            q=[(offset, code, 1.0) for offset, code in pose]
            + [(offset, code, t.counts_per_radian) for offset, code in counts],
            dq=[(offset, code, 1.0) for offset, code in (*base_velocity, *velocity)],
            finite=[*velocity, *current, *pose, *base_velocity],
            contact_offset=contact[0], feet=2, status_offset=status[0], fault_mask=protocol.FAULT_MASK,
            echoes=[offset for offset, _ in echoes], flags_offset=flags[0], mode_offset=-1, mode_value=0,
            state_sequence_offset=state_sequence[0], answer=[session[0], boot_echo[0]],
            setpoint_offset=currents[0][0], setpoint_is_torque=False,
            torque_limit=t.torque_limit, torque_per_amp=t.torque_per_amp, max_current=t.max_current,
            current_rate_limit=t.current_rate_limit, state_timeout=self.state_timeout,
        )


def create(settings: HardwareSettings) -> AtalanteHardware:
    """The ``atalante_udp`` hardware plugin (entry-point group ``hzd_hardware``), driving :func:`gait_robot_model`."""
    return AtalanteHardware(
        bridge_host=settings.peer_host, bridge_port=settings.peer_port or DEFAULT_BRIDGE_PORT,
        local_host=settings.local_host, local_port=settings.local_port,
        model=gait_robot_model(settings), state_timeout=settings.state_timeout, link_key=settings.link_key)


def gait_robot_model(settings: HardwareSettings) -> FlatFootModel:
    """The model of the robot the settings' gait walks, from the controller's model file (default the gait's):
    for a robot whose gaits carry a wearer (the exoskeleton's), the exoskeleton with that wearer; for another
    flat-foot robot, its descriptor's model (no wearer). A robot this process has not registered is a robot file's
    (registered by the process that loaded the file, not by the controller's control process, which creates the
    hardware): its model is its derived parameter file's. Without a gait: the exoskeleton with the ``subject`` of
    the settings (empty: no wearer). ValueError for a robot of another family."""
    gait = settings.gait
    if gait is None:
        return exoskeleton_model(None, settings.subject)
    model_file = settings.model_file or gait.model_file
    if not robots.is_known(gait.robot):
        return flat_foot_model(str(model_file))
    robot = robots.robot(gait.robot)
    if robot.wearers:
        return exoskeleton_model(gait)
    if robot.family != robots.FLAT_FOOT_3D:
        raise ValueError(f"atalante_udp drives flat-foot 3D robots; the gait's robot {gait.robot!r} is a "
                         f"{robot.family} one")
    return robot.build_model(model_file)


def exoskeleton_model(gait=None, subject: str = "") -> FlatFootModel:
    """The Atalante model with the gait's wearer (if the gait has one), else with ``subject``."""
    from hzd_core.human import HumanSubject

    if gait is not None:
        return build_model(HumanSubject.from_mapping((gait.targets or {}).get("subject")))
    return build_model(HumanSubject.from_text(subject))
