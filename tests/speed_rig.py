"""A robot walking on command as the speed-command system tests see it through the ROS graph (any robot).

The controller's own /diagnostics say when each command arrived (``speed_command_step``), at which footstrike
the gait for it took over (``speed_gait_step``) and the measured mean forward speed of every step
(``speed_step_history``, from the controller's state); a probe node publishes cmd_vel.
"""

from __future__ import annotations

import json
import math
import statistics
from dataclasses import dataclass

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Twist
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import UInt32

LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
STATUS = "/controller: control loop"


class SpeedRig:
    """controller_node and its simulated robot walking, and what the probe node sees of them. ``upright``:
    whether the simulator's summary (JSON) says the robot was still up at its end. ``board`` None: the
    controller alone, waiting for a robot (nothing walks, nothing can fall)."""

    def __init__(self, controller, board, summary, graph, upright):
        self.controller, self.board, self.summary, self.upright = controller, board, summary, upright
        self.node, self.executor = graph
        self.steps, self.values, self.modes, self.records = 0, {}, set(), []
        self.publisher = self.node.create_publisher(Twist, "/cmd_vel", 10)
        self.node.create_subscription(UInt32, "/controller/step_count", self._on_steps, LATCHED)
        self.node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diagnostics, 10)

    def _on_steps(self, message):
        self.steps = message.data

    def _on_diagnostics(self, message):
        for status in message.status:
            if status.name == STATUS:
                self.values = {item.key: item.value for item in status.values}
                self.modes.add(self.values.get("mode"))
                self.records.append(dict(self.values))

    def command(self, speed: float, publisher=None) -> None:
        message = Twist()
        message.linear.x = speed
        (publisher or self.publisher).publish(message)

    def spin_until(self, predicate, timeout: float = 120.0, what: str = "") -> None:
        for _ in range(int(timeout / 0.05)):
            self.executor.spin_once(timeout_sec=0.05)
            if predicate() or not self.controller.running or "damping" in self.modes:
                break
        self.check_walking()
        assert predicate(), (what, self.values, self.controller.log()[-3000:])

    def walk_to(self, steps: int) -> None:
        self.spin_until(lambda: self.steps >= steps and "speed_library" in self.values, what=f"{steps} steps")

    def check_walking(self) -> None:
        board_log = "" if self.board is None else self.board.log()[-2000:]
        assert self.controller.running and (self.board is None or self.board.running), \
            self.controller.log()[-3000:] + board_log
        assert "damping" not in self.modes, (self.history(), self.take_overs(), self.values,
                                             self.controller.log()[-3000:])

    def history(self) -> dict:
        """Measured speed by step count at the step's end, over every diagnostics message seen."""
        speeds = {}
        for record in self.records:
            for step, speed in json.loads(record.get("speed_step_history") or "[]"):
                speeds[int(step)] = float(speed)
        return speeds

    def take_overs(self) -> list[tuple[int, float]]:
        """(footstrike, speed) of every speed gait that took over, in order."""
        seen = []
        for record in self.records:
            step, speed = record.get("speed_gait_step"), record.get("speed_gait")
            if step and (not seen or seen[-1][0] != int(step)):
                seen.append((int(step), float(speed)))
        return seen

    def stop(self) -> None:
        assert self.controller.stop() == 0, self.controller.log()[-3000:]
        if self.board is not None:
            assert self.board.stop() == 0, self.board.log()[-3000:]
            summary = json.loads(self.summary.read_text())
            assert self.upright(summary), summary          # nothing fell
        assert "Traceback" not in self.controller.log(), self.controller.log()[-3000:]


@dataclass(frozen=True)
class ProfileStep:
    """One command of a speed profile and what the robot did with it."""

    speed: float
    command_step: int           # the step count when the controller took the command
    first: tuple[int, float]    # (footstrike, speed) of the first gait that took over after it
    reached: int                # the footstrike at which the gait of the command itself took over
    history: dict               # measured speed by step count at the step's end, at the end of its walk


def walk_profile(rig: SpeedRig, profile, walk_steps: int) -> list[ProfileStep]:
    """Command each speed of ``profile`` in turn and walk ``walk_steps`` steps once its own gait is in force."""
    results = []
    for speed in profile:
        before = len(rig.take_overs())
        # just after a footstrike: a command that arrives in a step's last few ms (the controller looks every
        # 20 ms) can only take effect a footstrike later, which the check below would take for a late take-over
        steps = rig.steps
        rig.spin_until(lambda steps=steps: rig.steps > steps, what="a footstrike")
        rig.command(speed)
        rig.spin_until(lambda speed=speed: rig.values.get("speed_commanded") == f"{speed:.4f}", what="command")
        command_step = int(rig.values["speed_command_step"])
        rig.spin_until(lambda speed=speed: rig.values.get("speed_gait") == f"{speed:.4f}", what="gait")
        reached = int(rig.values["speed_gait_step"])
        rig.walk_to(reached + walk_steps)
        # a regulator re-requests the gait in force with a correction at any footstrike: the command's first
        # gait is the first to take over after the step the command arrived in
        first = next(take_over for take_over in rig.take_overs()[before:] if take_over[0] > command_step)
        results.append(ProfileStep(speed, command_step, first, reached, rig.history()))
    return results


def check_profile(rig: SpeedRig, results, *, max_change: float, walk_steps: int, settle_steps: int,
                  tolerance: float, steady_tolerance: float) -> None:
    """Each command's first gait walked the step after the command's, its own gait came as soon as the rate
    limit allows, and from the ``settle_steps``-th step under the new gaits on, every measured step but one
    is within ``tolerance`` of the command, and the median of those steps' speeds within ``steady_tolerance``
    (the speed walked: a gait whose steps alternate about the command, as the exoskeleton's with a wearer does by
    up to 5 %, walks it; one stumble does not move it)."""
    for result in results:
        first_step, first_speed = result.first
        assert first_step <= result.command_step + 1, (result, rig.take_overs())
        steps_needed = math.ceil(abs(result.speed - first_speed) / max_change - 1e-9) + 1 \
            if first_speed != result.speed else 1
        assert result.reached - result.command_step <= steps_needed + 1, (result, rig.take_overs())
        # per-step speed by the step count at the step's end: the step ending at first_step + 1 walked it first
        window = range(first_step + settle_steps, result.reached + walk_steps + 1)
        settled = [result.history[k] for k in window if k in result.history]
        assert len(settled) >= 3, result
        errors = [abs(v - result.speed) / result.speed for v in settled]
        assert sum(error > tolerance for error in errors) <= 1, (result.speed, [round(v, 3) for v in settled])
        walked = statistics.median(settled)
        assert abs(walked - result.speed) <= steady_tolerance * result.speed, (result.speed, walked,
                                                                               [round(v, 3) for v in settled])
    assert int(rig.values["speed_blend_errors"]) == 0, rig.values
