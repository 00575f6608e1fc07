"""The simulated AMBER-3M motor board: MuJoCo behind the real UDP protocol.

``--robot-file FILE`` simulates another planar point-foot biped behind the same board: the one a robot
description file describes (docs/robots.md), built from the parameter file derived from its URDF, its
board numbers (currents, encoder counts) from that file's ``transmission``.

Every tick (1 kHz) the board

1. sends a STATE packet of the simulated robot (encoders in counts, boom, contact, status),
2. applies the newest valid COMMAND (current -> torque through the transmission, clamped;
   zero current when disabled or when no command came for ``COMMAND_TIMEOUT_TICKS``),
3. steps MuJoCo by one millisecond.

With ``hold_until_enabled`` (default) the robot is held in its initial pose, as an operator holds
it on the boom, until the first enabled command arrives: physics starts with the controller, not
while the controller process is still starting.

``--realtime`` (default) paces ticks with absolute deadlines on ``time.monotonic()``, waiting
in ``select()`` so commands are timestamped when they arrive; overruns and skipped ticks are
``hzd_core.timing``'s (up to ``MAX_LAG_TICKS`` behind it catches up, further behind it skips ahead).
``--no-realtime`` runs in lockstep as fast as the driver answers: after each STATE it waits up
to ``--lockstep-timeout`` for the command computed from that state, then steps.

Malformed, foreign, out-of-order and bad-checksum datagrams are dropped and counted. On exit
the board prints one line ``SUMMARY {json}`` (counters, ticks, round-trip latency percentiles)
and writes it to ``--summary PATH`` if given. With ``--board-port 0`` the OS picks the port; the
first line printed is ``sim_board listening on HOST:PORT``.
"""

from __future__ import annotations

import argparse
import functools
import sys
from pathlib import Path

import numpy as np

from amber_driver import protocol
from amber_driver.transmission import Transmission, default_model_file
from hzd_core.models.robot_files import load_robot_file
from hzd_core.sim.served import (
    TICK,
    ServedSimulator,
    check_served_arguments,
    serve_main,
    served_argument_parser,
)
from hzd_core.udp import UdpEndpoint, random_nonce

COMMAND_TIMEOUT_TICKS = 50       # board safety: no command for 50 ms -> zero current
INT32 = (-(2**31), 2**31 - 1)


class SimBoard(ServedSimulator):
    """One simulated board around a ``PlanarMujocoSim``; drive it with ``run()`` or ``tick()``."""

    def __init__(self, sim, *, board_host: str = "127.0.0.1", board_port: int = 0,
                 driver_host: str = "127.0.0.1", driver_port: int, transmission: Transmission | None = None,
                 hold_until_enabled: bool = True, boot_nonce: int | None = None, link_key: bytes | None = None):
        super().__init__()
        self.sim = sim
        self.held = bool(hold_until_enabled)
        self.held_ticks = 0
        self.transmission = transmission or Transmission.from_parameters(sim.parameters)
        self.endpoint = UdpEndpoint(local_host=board_host, local_port=board_port, peer_host=driver_host,
                                    peer_port=driver_port, decode=protocol.decode_command,
                                    nonce=boot_nonce or random_nonce(), key=link_key)
        self.substeps = max(1, round(TICK / sim.timestep))
        self.applied_torque = np.zeros(protocol.NUM_JOINTS)
        self._clamped = False

    # ------------------------------------------------------------ one tick
    def step_physics(self) -> None:
        torque = self._torque_to_apply()
        if self.held and self._command is not None and self._command.enable:
            self.held = False
        if self.held:
            self.held_ticks += 1
        else:
            self.sim.step(torque, n=self.substeps)
        self.ticks += 1

    def state_datagram(self, sequence: int) -> bytes:
        return protocol.encode_state(self.state_packet(sequence))

    def state_packet(self, sequence: int) -> protocol.StatePacket:
        q, dq, contact = self.sim.state()
        t = self.transmission
        counts = np.clip(t.joint_angle_to_counts(q[3:]), *INT32)
        rates = np.clip(np.rint(dq[3:] * t.joint_counts_per_radian), *INT32)
        return protocol.StatePacket(
            sequence=sequence, timestamp_us=int(round(self.sim.time * 1e6)),
            encoder_counts=tuple(int(c) for c in counts), encoder_velocity=tuple(int(r) for r in rates),
            boom_x=float(q[0]), boom_z=float(q[1]), boom_pitch_counts=t.pitch_to_counts(q[2]),
            boom_dx=float(dq[0]), boom_dz=float(dq[1]), boom_dpitch=float(dq[2]),
            contact_bits=protocol.contact_bits(bool(contact[0]), bool(contact[1])), status=int(self.status()),
            **self.echoes(),
        )

    def status(self) -> protocol.Status:
        status = protocol.Status.OK
        enabled = self._command is not None and self._command.enable
        if enabled and self.ticks - self._command_tick > COMMAND_TIMEOUT_TICKS:
            status |= protocol.Status.COMMAND_TIMEOUT
        if not enabled:
            status |= protocol.Status.DISABLED
        if self._clamped:
            status |= protocol.Status.CURRENT_CLAMPED
        return status

    def driving(self) -> bool:
        command = self._command
        return command is not None and command.enable and self.ticks - self._command_tick <= COMMAND_TIMEOUT_TICKS

    def pose(self) -> dict:
        return {"q": self.sim.state()[0].tolist()}

    def _torque_to_apply(self) -> np.ndarray:
        command = self._command
        if not self.driving():
            self._clamped = False
            self.applied_torque = np.zeros(protocol.NUM_JOINTS)
            return self.applied_torque
        setpoints = np.asarray(command.setpoints, dtype=float)
        t = self.transmission
        if command.mode is protocol.CommandMode.CURRENT:
            self._clamped = bool(np.any(np.abs(setpoints) > t.current_limit))
            torque = t.current_to_torque(setpoints)
        else:
            torque = t.clamp_torque(setpoints)
            self._clamped = bool(np.any(torque != setpoints))
        self.applied_torque = torque
        return torque

    def summary(self) -> dict:
        return {
            **super().summary(),
            "robot": self.sim.parameters["name"],
            "held_ticks": self.held_ticks,
            "sim_time": self.sim.time,
            "applied_torque": self.applied_torque.tolist(),
            "status": int(self.status()),
        }


# ---------------------------------------------------------------- command line
def parse_arguments(argv=None) -> argparse.Namespace:
    parser = served_argument_parser("sim_board", __doc__.split("\n\n")[0], peer="board", port=25000)
    parser.add_argument("--terrain", default="flat", help="flat | slope:DEG[@X] | step:HEIGHT@X | rough:AMP:SEED[@X]")
    parser.add_argument("--timestep", type=float, default=0.0005, help="MuJoCo timestep (s)")
    parser.add_argument("--friction", type=float, default=0.8, help="foot-ground friction coefficient")
    parser.add_argument("--hold-until-enabled", action=argparse.BooleanOptionalAction, default=True,
                        help="hold the robot in its initial pose until the first enabled command (default on)")
    parser.add_argument("--robot-file", type=Path, metavar="FILE",
                        help="simulate the planar biped of this robot description file (YAML over a URDF, "
                        "docs/robots.md) from its derived parameter file, motor board included (default: AMBER-3M)")
    return check_served_arguments(parser, parser.parse_args(argv))


def build_sim(arguments: argparse.Namespace):
    """The simulated robot of the command line, in its initial state."""
    from hzd_core.planar.mujoco import PlanarMujocoSim

    sim = PlanarMujocoSim(terrain=arguments.terrain, timestep=arguments.timestep, friction=arguments.friction,
                         model_file=model_file(arguments.robot_file))
    sim.reset(*initial_state(sim, arguments.initial_gait))
    return sim


def initial_state(sim, gait_file: Path | None):
    """The gait's post-impact state with the lower foot put on the ground, or standing."""
    if gait_file is None:
        return sim.standing_configuration(), np.zeros(sim.model.nv)
    from hzd_core.gait import Gait

    gait = Gait.load(gait_file)
    if list(gait.coordinates) != sim.coordinate_names:
        raise ValueError(f"gait coordinates {gait.coordinates} do not match the robot's {sim.coordinate_names}")
    return sim.place_on_ground(gait.post_impact_q), gait.post_impact_dq


def model_file(robot_file: Path | None) -> Path:
    """The parameter file the simulated robot is built from: AMBER-3M's, or the one derived from ``robot_file``
    (loaded, checked against Pinocchio on its URDF and registered, so that its gaits load as a packaged robot's)."""
    if robot_file is None:
        return default_model_file()
    return load_robot_file(robot_file).robot.model_file


def main(argv=None) -> int:
    arguments = parse_arguments(argv)
    return serve_main("sim_board", "board", arguments, build_sim,
                      functools.partial(SimBoard, hold_until_enabled=arguments.hold_until_enabled))


if __name__ == "__main__":
    sys.exit(main())
