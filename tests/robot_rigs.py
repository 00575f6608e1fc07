"""Each robot's protocol as a test plays it by hand: the one place the contract tests know a robot.

A ``Rig`` says how to build a valid STATE datagram, how to read a COMMAND back, how to make the
robot's hardware interface on a given peer port, and which gait the controller walks on it. The
hardware-contract tests are parametrised over ``RIGS``: a new robot adds one rig here. A played
board has a boot nonce (``BOOT`` unless told) and answers a driver by echoing its session and the
sequence of its newest command (``answer``); a STATE answering nothing drives no enabled command.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
BOOT = 0x5EED0001          # the played board's boot nonce


@dataclass(frozen=True)
class Rig:
    name: str                 # the hardware plugin
    joints: int
    state_size: int
    gait_file: Path
    protocol: object

    def state(self, sequence: int, *, boot: int = BOOT, session: int = 0, command: int = 0) -> bytes:
        """A valid STATE datagram in a standing pose, numbered ``sequence``, of the board booted as ``boot``,
        answering ``command`` of ``session`` (0, 0: answering nothing)."""
        raise NotImplementedError

    def answer(self, driver, sequence: int, *, boot: int = BOOT) -> bytes:
        """STATE ``sequence`` answering the newest command ``driver`` (a PacketHardware or NativeDriver) sent."""
        return self.state(sequence, boot=boot, session=driver.session, command=driver.last_command_sequence)

    def command(self, sequence: int) -> bytes:
        """A valid COMMAND datagram (the wrong direction for a driver)."""
        raise NotImplementedError

    def read_command(self, data: bytes) -> tuple[bool, np.ndarray]:
        """(ENABLE set, setpoints) of a COMMAND datagram."""
        raise NotImplementedError

    def hardware(self, peer_port: int, clock, state_timeout: float = 0.005, link_key: bytes | None = None):
        from hzd_core.hardware import HardwareSettings, create_hardware

        hardware = create_hardware(self.name, HardwareSettings(peer_port=peer_port, state_timeout=state_timeout,
                                                               link_key=link_key))
        hardware._clock = clock                      # the test's clock: staleness without sleeping
        return hardware


class AmberRig(Rig):
    def __init__(self):
        from amber_driver import protocol

        super().__init__("amber_udp", 4, protocol.STATE_SIZE,
                         REPO / "docs" / "results" / "gaits" / "amber3m_w1_1_w2_1.yaml", protocol)

    def state(self, sequence: int, *, boot: int = BOOT, session: int = 0, command: int = 0) -> bytes:
        from amber_driver.transmission import Transmission

        p = self.protocol
        counts = Transmission.from_file().joint_angle_to_counts((0.1, 0.4, -0.2, 0.3))
        return p.encode_state(p.StatePacket(
            sequence=sequence, timestamp_us=sequence * 1000, encoder_counts=tuple(int(c) for c in counts),
            encoder_velocity=(0, 0, 0, 0), boom_x=0.0, boom_z=0.85, boom_pitch_counts=0, boom_dx=0.0,
            boom_dz=0.0, boom_dpitch=0.0, contact_bits=p.contact_bits(True, False), status=0, boot_nonce=boot,
            session_echo=session, command_echo=command))

    def command(self, sequence: int) -> bytes:
        p = self.protocol
        return p.encode_command(p.CommandPacket(sequence, 0, p.CommandMode.CURRENT, True, 0, (0.0,) * 4))

    def read_command(self, data: bytes):
        packet = self.protocol.decode_command(data)
        return packet.enable, np.array(packet.setpoints)


class AtalanteRig(Rig):
    def __init__(self):
        from atalante_driver import protocol

        super().__init__("atalante_udp", 12, protocol.STATE_SIZE,
                         REPO / "docs" / "results" / "atalante" / "gaits" / "atalante_subject0_w1_1_w2_0.001.yaml",
                         protocol)

    def state(self, sequence: int, *, boot: int = BOOT, session: int = 0, command: int = 0) -> bytes:
        p = self.protocol
        return p.encode_state(p.StatePacket(
            sequence=sequence, timestamp_us=sequence * 1000, encoder_counts=(0,) * 12, joint_velocity=(0.0,) * 12,
            measured_current=(0.0,) * 12, drive_status=(1,) * 12, base_pose=(0.0, 0.0, 0.9, 0.0, 0.0, 0.0),
            base_velocity=(0.0,) * 6, contact_bits=p.contact_bits(True, True), status=0, boot_nonce=boot,
            session_echo=session, command_echo=command))

    def command(self, sequence: int) -> bytes:
        p = self.protocol
        return p.encode_command(p.CommandPacket(sequence, 0, True, 0, (0.0,) * 12))

    def read_command(self, data: bytes):
        packet = self.protocol.decode_command(data)
        return packet.enable, np.array(packet.currents)


def rigs() -> list[Rig]:
    return [AmberRig(), AtalanteRig()]


RIG_NAMES = ["amber", "atalante"]


class Clock:
    """A clock the test moves by hand."""

    def __init__(self):
        self.now = 5000.0

    def __call__(self):
        return self.now
