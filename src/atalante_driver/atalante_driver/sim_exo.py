"""The simulated exoskeleton: MuJoCo (exoskeleton + human inside) behind the bridge's UDP protocol.

``--robot-file FILE`` simulates another flat-foot 3D biped behind the same bridge: the one a robot description
file describes (docs/robots.md), built from the parameter file derived from its URDF, its drives' numbers
(currents, encoder counts) from that file's ``transmission``; it carries no wearer.

It plays the motor-driver bridge: every tick (1 kHz) it

1. takes the newest valid COMMAND (motor currents),
2. sends a STATE packet: joint encoders in counts, joint velocities, the currents the drives
   apply, the floating-base pose and velocity as a state estimator would report them (here
   the simulator's exact values), sole contact flags (normal force > threshold), status bits,
3. turns the currents into joint torques (current clamp, gear ratio * torque constant, torque
   clamp) and steps MuJoCo by one millisecond. Zero current when the command is disabled, or
   when no valid command came within the drives' watchdog (``command_watchdog`` in the yaml).

``--hold-until-command`` keeps the exoskeleton on its stand (the physics does not step, the state
is still sent) until the first enabled command arrives, so a controller that starts late finds it
standing.

``--realtime`` (default) paces ticks with absolute deadlines on ``time.monotonic()``, waiting in
``select()`` so commands are taken as they arrive; overruns and skipped ticks are
``hzd_core.timing``'s (up to ``MAX_LAG_TICKS`` behind it catches up, further behind it skips ahead).
``--no-realtime`` runs in lockstep: after each STATE it waits up to
``--lockstep-timeout`` for the command computed from that state, then steps.

Malformed, foreign, out-of-order and bad-checksum datagrams are dropped and counted. On exit it
prints one line ``SUMMARY {json}`` and writes it to ``--summary PATH`` if given. With
``--bridge-port 0`` the OS picks the port; the first line printed is
``sim_exo listening on HOST:PORT``.
"""

from __future__ import annotations

import argparse
import functools
import sys
from pathlib import Path

import numpy as np

from atalante_driver import protocol
from atalante_driver.transmission import Transmission
from hzd_core.models.robot_files import load_robot_file
from hzd_core.robots import FLAT_FOOT_3D, PLANAR_POINT_FOOT
from hzd_core.sim.served import (
    TICK,
    ServedSimulator,
    check_served_arguments,
    serve_main,
    served_argument_parser,
)
from hzd_core.udp import UdpEndpoint, random_nonce

INT32 = (-(2**31), 2**31 - 1)


class SimExo(ServedSimulator):
    """The bridge around a ``FlatFootMujocoSim``; drive it with ``run()`` or ``tick()``."""

    def __init__(self, sim, *, bridge_host: str = "127.0.0.1", bridge_port: int = 0,
                 driver_host: str = "127.0.0.1", driver_port: int, hold_until_command: bool = False,
                 boot_nonce: int | None = None, link_key: bytes | None = None):
        super().__init__()
        self.sim = sim
        self.transmission = Transmission.from_model(sim.model)
        self.watchdog_ticks = int(round(float(sim.model.parameters["drivers"]["command_watchdog"]) / TICK))
        self.endpoint = UdpEndpoint(local_host=bridge_host, local_port=bridge_port, peer_host=driver_host,
                                    peer_port=driver_port, decode=protocol.decode_command,
                                    nonce=boot_nonce or random_nonce(), key=link_key)
        self.substeps = max(1, round(TICK / sim.timestep))
        self.hold_until_command = hold_until_command
        self.held_ticks = 0
        self._ever_enabled = False
        self.watchdog_trips = 0
        self.applied_current = np.zeros(protocol.NUM_JOINTS)
        self.applied_torque = np.zeros(protocol.NUM_JOINTS)
        self._clamped = np.zeros(protocol.NUM_JOINTS, dtype=bool)
        self._was_stale = True
        self.drives_enabled = False

    # ------------------------------------------------------------ one tick
    def step_physics(self) -> None:
        torque = self._torque_to_apply()
        self._ever_enabled = self._ever_enabled or self.drives_enabled
        if self.hold_until_command and not self._ever_enabled:
            self.held_ticks += 1           # still on its stand: time passes, the physics does not
        else:
            self.sim.step(torque, steps=self.substeps)
        self.ticks += 1

    def driving(self) -> bool:
        return self.drives_enabled

    def pose(self) -> dict:
        return {"q": self.sim.q.tolist(), "com_height": float(self.sim.center_of_mass()[2])}

    @property
    def command_stale(self) -> bool:
        return self.ticks - self._command_tick > self.watchdog_ticks

    def state_datagram(self, sequence: int) -> bytes:
        return protocol.encode_state(self.state_packet(sequence))

    def state_packet(self, sequence: int) -> protocol.StatePacket:
        q, dq = self.sim.q, self.sim.dq
        right, left = (bool(flag) for flag in self.sim.foot_contacts())
        counts = np.clip(self.transmission.angle_to_counts(q[6:]), *INT32)
        enabled = protocol.DriveStatus.ENABLED if self.drives_enabled else protocol.DriveStatus.OK
        drives = [int(enabled | (protocol.DriveStatus.CURRENT_CLAMPED if clamped else 0)) for clamped in self._clamped]
        return protocol.StatePacket(
            sequence=sequence, timestamp_us=int(round(self.sim.time * 1e6)),
            encoder_counts=tuple(int(count) for count in counts), joint_velocity=tuple(float(v) for v in dq[6:]),
            measured_current=tuple(float(i) for i in self.applied_current), drive_status=tuple(drives),
            base_pose=tuple(float(v) for v in q[:6]), base_velocity=tuple(float(v) for v in dq[:6]),
            contact_bits=protocol.contact_bits(right, left), status=int(self.status()),
            **self.echoes(),
        )

    def status(self) -> protocol.Status:
        status = protocol.Status.OK
        if self._command is None or not self._command.enable:
            status |= protocol.Status.DISABLED
        elif self.command_stale:
            status |= protocol.Status.COMMAND_TIMEOUT
        if np.any(self._clamped):
            status |= protocol.Status.CURRENT_CLAMPED
        return status

    def _torque_to_apply(self) -> np.ndarray:
        command = self._command
        stale = self.command_stale
        if stale and not self._was_stale and command is not None:
            self.watchdog_trips += 1
        self._was_stale = stale
        self.drives_enabled = command is not None and command.enable and not stale
        if not self.drives_enabled:
            self._clamped[:] = False
            self.applied_current = np.zeros(protocol.NUM_JOINTS)
        else:
            requested = np.asarray(command.currents, dtype=float)
            self.applied_current = self.transmission.clamp_current(requested)
            self._clamped = self.applied_current != requested
        self.applied_torque = self.transmission.current_to_torque(self.applied_current)
        return self.applied_torque

    def summary(self) -> dict:
        return {
            **super().summary(),
            "robot": self.sim.model.name,
            "sim_time": self.sim.time,
            "watchdog_trips": self.watchdog_trips,
            "held_ticks": self.held_ticks,
            "applied_current": self.applied_current.tolist(),
        }


# ---------------------------------------------------------------- command line
def parse_subject(text: str | None, random_seed: int | None):
    """'HEIGHT,MASS[,THIGH,SHANK]' or a seeded random subject; None: the empty exoskeleton."""
    from hzd_core.human import HumanSubject, random_subjects

    if text is not None and random_seed is not None:
        raise ValueError("give --subject or --random-subject, not both")
    if random_seed is not None:
        return random_subjects(1, seed=random_seed)[0]
    return HumanSubject.from_text(text)


def parse_arguments(argv=None) -> argparse.Namespace:
    parser = served_argument_parser("sim_exo", __doc__.split("\n\n")[0], peer="bridge", port=26000)
    parser.add_argument("--subject", help="human inside: HEIGHT,MASS[,THIGH,SHANK] (m, kg); default: empty")
    parser.add_argument("--random-subject", type=int, metavar="SEED", help="a seeded random subject instead")
    parser.add_argument("--hold-until-command", action="store_true",
                        help="keep the exoskeleton on its stand (physics frozen) until the first enabled command")
    parser.add_argument("--robot-file", type=Path, metavar="FILE",
                        help="simulate the flat-foot 3D biped of this robot description file (YAML over a URDF, "
                        "docs/robots.md) from its derived parameter file, drives included (default: the exoskeleton)")
    return check_served_arguments(parser, parser.parse_args(argv))


def build_sim(arguments: argparse.Namespace):
    """The simulated robot of the command line (the exoskeleton with its wearer, or a robot file's), in its
    initial state."""
    from hzd_core.flat_foot.mujoco import FlatFootMujocoSim

    model = simulated_model(arguments)
    sim = FlatFootMujocoSim(model)
    sim.reset(*initial_state(model, arguments.initial_gait))
    return sim


def simulated_model(arguments: argparse.Namespace):
    """The exoskeleton with the command line's wearer, or the model of ``--robot-file``'s robot (loaded, checked
    against Pinocchio on its URDF and registered, so that its gaits load as a packaged robot's)."""
    from hzd_core.atalante.model import build_model

    if arguments.robot_file is None:
        return build_model(parse_subject(arguments.subject, arguments.random_subject))
    if arguments.subject is not None or arguments.random_subject is not None:
        raise ValueError("a robot file's robot carries no wearer: give --robot-file or --subject/--random-subject")
    robot = load_robot_file(arguments.robot_file).robot
    if robot.family != FLAT_FOOT_3D:
        boards = {PLANAR_POINT_FOOT: " (sim_board --robot-file simulates those)"}
        elsewhere = boards.get(robot.family, " (no simulated board has it)")
        raise ValueError(f"{arguments.robot_file}: family: sim_exo simulates flat-foot 3D robots; {robot.name!r} is a "
                         f"{robot.family} one{elsewhere}")
    model = robot.build_model()
    protocol.check_joints(model.name, model.actuated)
    return model


def initial_state(model, gait_file: Path | None):
    """The gait's post-impact state, or the standing posture."""
    if gait_file is None:
        return model.standing_configuration(), np.zeros(model.nq)
    from hzd_core.gait import Gait

    gait = Gait.load(gait_file)
    if gait.robot != model.name:
        raise ValueError(f"{gait_file}: the gait is for robot {gait.robot!r}, this simulator's is {model.name!r}")
    if list(gait.coordinates) != list(model.coordinates):
        raise ValueError(f"gait coordinates {gait.coordinates} do not match {model.name}'s {model.coordinates}")
    return gait.post_impact_q, gait.post_impact_dq


def main(argv=None) -> int:
    arguments = parse_arguments(argv)
    return serve_main("sim_exo", "bridge", arguments, build_sim,
                      functools.partial(SimExo, hold_until_command=arguments.hold_until_command))


if __name__ == "__main__":
    sys.exit(main())
