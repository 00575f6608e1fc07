"""AmberUdpHardware: the AMBER-3M motor boards as a ``hzd_core.hardware.HardwareInterface``.

No ROS here: the controller runs this class in its own process and calls ``read()`` /
``write()`` every tick (ros2_control style). ``read()`` never blocks: it drains the socket
and converts the newest STATE packet into a ``RobotState`` in the model's coordinates:

* ``q = (x, z, pitch, q_hipR, q_kneeR, q_hipL, q_kneeL)``: boom x/z, torso encoder pitch,
  joint encoders through the gear; ``dq`` likewise; ``contact = [right_foot, left_foot]``;
* ``stamp`` is ``time.monotonic()`` when the packet was received (the controller's clock);
* ``status`` holds only the board's FAULT bits (0 = healthy; a controller damps on non-zero);
  ``extra`` carries ``board_time`` (s, the board's clock) and ``board_status_bits`` (all bits,
  information such as DISABLED included).

Lifecycle, staleness, the state watchdog (no ENABLE without a fresh state), the refusal of
non-finite commands and the counters are ``hzd_core.hardware.PacketHardware``'s, the same for
every robot. What is AMBER's: an enabled command clamps the joint torques to the limit,
converts them to motor currents through the transmission and sends one COMMAND.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import yaml

from amber_driver import protocol
from amber_driver.transmission import Transmission, default_model_file
from hzd_core.hardware import HardwareSettings, PacketHardware, RobotState
from hzd_core.udp import UdpEndpoint

DEFAULT_BOARD_PORT = 25000
DEFAULT_STATE_TIMEOUT = 0.005     # s: five missed 1 kHz packets


class AmberUdpHardware(PacketHardware):
    """The motor boards over UDP. Options are keyword-only; nothing opens before ``configure``."""

    status_name = "board"

    def __init__(self, *, board_host: str = "127.0.0.1", board_port: int = DEFAULT_BOARD_PORT,
                 local_host: str = "127.0.0.1", local_port: int = 0, model_file: str | Path | None = None,
                 state_timeout: float = DEFAULT_STATE_TIMEOUT,
                 command_mode: protocol.CommandMode = protocol.CommandMode.CURRENT,
                 clock=time.monotonic, link_key: bytes | None = None):
        with open(model_file or default_model_file()) as handle:
            parameters = yaml.safe_load(handle)
        super().__init__(
            endpoint=UdpEndpoint(local_host=local_host, local_port=local_port, peer_host=board_host,
                                 peer_port=board_port, decode=protocol.decode_state, key=link_key),
            coordinate_names=parameters["coordinates"], joint_names=parameters["actuated"],
            state_timeout=state_timeout, clock=clock,
        )
        if len(self.joint_names) != protocol.NUM_JOINTS:
            raise ValueError(f"the protocol carries {protocol.NUM_JOINTS} joints, the model has {self.joint_names}")
        self.transmission = Transmission.from_parameters(parameters)
        joint_counts = [self.transmission.joint_counts_per_radian] * protocol.NUM_JOINTS
        self._raw_per_q = np.array([1.0, 1.0, self.transmission.pitch_counts_per_radian] + joint_counts)
        self._raw_per_dq = np.array([1.0, 1.0, 1.0] + joint_counts)
        self.command_mode = protocol.CommandMode(command_mode)
        self._command_sequence = 0
        self.last_command_torque = np.zeros(protocol.NUM_JOINTS)
        self.last_command_current = np.zeros(protocol.NUM_JOINTS)

    @property
    def board_address(self) -> tuple[str, int]:
        """The only address STATE packets are accepted from, and where commands go."""
        return self._endpoint.peer

    # ------------------------------------------------------------ read
    def state_from_packet(self, packet: protocol.StatePacket, *, stamp: float) -> RobotState:
        # one array and one division each (this runs every tick): raw fields in q order over the
        # transmission's counts per radian (1 for the boom's SI fields; the same numbers as
        # Transmission.counts_to_joint_angle / counts_to_pitch, to the bit)
        q = np.array((packet.boom_x, packet.boom_z, packet.boom_pitch_counts, *packet.encoder_counts),
                     dtype=float) / self._raw_per_q
        dq = np.array((packet.boom_dx, packet.boom_dz, packet.boom_dpitch, *packet.encoder_velocity),
                      dtype=float) / self._raw_per_dq
        return RobotState(
            stamp=stamp, q=q, dq=dq, contact=np.array(packet.contact, dtype=bool),
            sequence=packet.sequence, status=packet.status & protocol.FAULT_MASK,
            extra={"board_time": packet.timestamp_us * 1e-6, "board_status_bits": packet.status},
        )

    # ------------------------------------------------------------ write
    def _command(self, torque: np.ndarray) -> None:
        self._send(torque, enable=True)

    def _disable(self) -> None:
        self._send(np.zeros(protocol.NUM_JOINTS), enable=False)

    def _send(self, torque: np.ndarray, *, enable: bool) -> None:
        torque = self.transmission.clamp_torque(torque)
        current = self.transmission.torque_to_current(torque)
        setpoints = current if self.command_mode is protocol.CommandMode.CURRENT else torque
        self._command_sequence = (self._command_sequence + 1) % protocol.SEQUENCE_MODULUS
        packet = protocol.CommandPacket(
            sequence=self._command_sequence, timestamp_us=int(self._clock() * 1e6), mode=self.command_mode,
            enable=enable, setpoints=tuple(setpoints.tolist()), **self._answer(),
        )
        if self._endpoint.send(protocol.encode_command(packet), packet.sequence):
            self.last_command_torque = torque
            self.last_command_current = current

    # ------------------------------------------------------------ the compiled driver
    def native_protocol(self):
        """This board's packets and transmission as ``hzd_core.native.layout.Protocol`` (for
        ``hzd_core.native.driver.NativeDriver``): offsets from the protocol's struct formats, scales from
        the transmission, the command mode of this hardware."""
        from hzd_core.native.driver import make_protocol

        state = protocol.field_offsets(protocol.STATE_BODY)     # in decode_state's order
        counts, velocity = state[0:4], state[4:8]
        boom_x, boom_z, pitch, boom_dx, boom_dz, boom_dpitch, contact, status, *echoes = state[8:]
        q_fields = (boom_x, boom_z, pitch, *counts)                      # state_from_packet's q order
        dq_fields = (boom_dx, boom_dz, boom_dpitch, *velocity)
        mode, flags, state_sequence, *setpoints, session, boot_echo = protocol.field_offsets(protocol.COMMAND_BODY)
        t = self.transmission
        joints = protocol.NUM_JOINTS
        return make_protocol(
            framing=protocol.FRAMING, state_size=protocol.STATE_SIZE, command_size=protocol.COMMAND_SIZE,
            q=[(offset, code, scale) for (offset, code), scale in zip(q_fields, self._raw_per_q.tolist(), strict=True)],
            dq=[(offset, code, scale)
                for (offset, code), scale in zip(dq_fields, self._raw_per_dq.tolist(), strict=True)],
            finite=[boom_x, boom_z, boom_dx, boom_dz, boom_dpitch],
            contact_offset=contact[0], feet=2, status_offset=status[0], fault_mask=protocol.FAULT_MASK,
            echoes=[offset for offset, _ in echoes],
            flags_offset=flags[0], mode_offset=mode[0], mode_value=int(self.command_mode),
            state_sequence_offset=state_sequence[0], answer=[session[0], boot_echo[0]],
            setpoint_offset=setpoints[0][0],
            setpoint_is_torque=self.command_mode is protocol.CommandMode.TORQUE,
            # Transmission.clamp_torque, torque_to_current: the tighter limit in both units
            torque_limit=[t.torque_clamp] * joints, torque_per_amp=[t.joint_torque_per_amp] * joints,
            max_current=[t.current_limit] * joints, current_rate_limit=float("inf"),
            state_timeout=self.state_timeout,
        )


def create(settings: HardwareSettings) -> AmberUdpHardware:
    """The ``amber_udp`` hardware plugin (entry-point group ``hzd_hardware``)."""
    gait_model = getattr(settings.gait, "model_file", None)
    return AmberUdpHardware(
        board_host=settings.peer_host, board_port=settings.peer_port or DEFAULT_BOARD_PORT,
        local_host=settings.local_host, local_port=settings.local_port,
        model_file=settings.model_file or gait_model, state_timeout=settings.state_timeout or DEFAULT_STATE_TIMEOUT,
        link_key=settings.link_key)
