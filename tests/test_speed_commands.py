"""Walking on command: AMBER-3M in MuJoCo (controller_node + amber_driver sim_board) steered by cmd_vel.

A probe node publishes forward speed commands while the robot walks; the controller's own /diagnostics say
when each command arrived (``speed_command_step``), at which footstrike the gait for it took over
(``speed_gait_step``) and the measured mean hip speed of every step (``speed_step_history``, from the
controller's state). Bad commands (NaN, inf, far beyond the range, a 1 kHz flood, two publishers) must be
refused or clamped and counted, and the joint reference (``controller/command``) must stay continuous.
"""

from __future__ import annotations

import json
import math
import statistics
import threading
import time

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Twist
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import UInt32
from support import REPO, start_walking_amber

LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
SAMPLES = QoSProfile(depth=100, reliability=ReliabilityPolicy.BEST_EFFORT)
GAIT = REPO / "docs" / "results" / "gaits" / "amber3m_w1_1_w2_1.yaml"      # walks 0.377 m/s
STATUS = "/controller: control loop"
# The demo's 50 ms limit tripped in 3 of 8 runs here with the machine's two cores shared (load 5): stalls of
# 51-105 ms, before and during the flood alike. These tests measure speed commands, not the host's timing
# (as test_two_robots), so they allow 100 ms.
STALE_TIMEOUT = "0.1"
PROFILE = (0.45, 0.6, 0.45)         # m/s; 0.6 - 0.45 is more than one step's change: two steps to reach it
MAX_CHANGE = 0.1                    # m/s per step (the default)
WALK_STEPS = 10                     # steps walked at each commanded speed once its gait is in force
# The hip's mean speed over a step, against the command. A gait switch leaves the robot on the old gait's
# orbit; the new one attracts it at the zero dynamics' rate (about 0.6 of the speed error left after each
# step), so the measured speed is within 5 % 5-6 steps after the command (three steps after its gait took
# over, two more for the rate limit on a 0.15 m/s change), not three: measured over the profile, steps
# 5, 6 and 6. The test allows 8, and 3.5 % for the median of the steps from there (measured 1.3-2.5 % slow,
# still closing in). One step in the window may miss: with the host's two cores loaded (load 6-7) a late tick
# makes the robot stumble now and then, one step at 0.357 m/s of 0.45 in 1 run of 6.
SPEED_TOLERANCE = 0.05
SETTLE_STEPS = 8
STEADY_TOLERANCE = 0.035
# The largest change of a commanded joint position from one tick to the next that the commanded velocity does
# not account for (rad), with the post-impact blend starting from the last command (filter_reference
# command; the default, actual, restarts each step from the measured joints by design). Measured 4.7-5.1e-3
# on the fixed gait (the velocity's jump at impact over half a tick) and 5.9-7.5e-3 through bad commands and
# the flood; a switch between gaits 0.1 m/s apart without the blend jumps 0.027-0.083 rad at tau = 0.
MAX_REFERENCE_JUMP = 0.015


class Rig:
    """controller_node and sim_board walking, and what the probe node sees of them."""

    def __init__(self, processes, graph, tmp_path, *parameters):
        self.controller, self.board = start_walking_amber(
            processes, tmp_path, "diagnostics_rate:=10.0", f"max_speed_change_per_step:={MAX_CHANGE}", *parameters,
            stale_timeout=STALE_TIMEOUT, gait=GAIT)
        self.summary = tmp_path / "sim.json"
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
        assert self.controller.running and self.board.running, self.controller.log()[-3000:] + self.board.log()[-2000:]
        assert "damping" not in self.modes, (self.values, self.controller.log()[-3000:])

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
        assert self.board.stop() == 0, self.board.log()[-3000:]
        driven = json.loads(self.summary.read_text())["driven_pose"]["q"]
        assert driven[1] > 0.75, driven          # the hip stayed up: nothing fell
        assert "Traceback" not in self.controller.log(), self.controller.log()[-3000:]


def test_speed_commands_take_over_at_the_next_footstrike_and_the_robot_walks_them(processes, graph, tmp_path):
    rig = Rig(processes, graph, tmp_path)
    rig.walk_to(3)
    assert rig.values["speed_library"].startswith(str(REPO)), rig.values["speed_library"]
    results = []
    for speed in PROFILE:
        before = len(rig.take_overs())
        rig.command(speed)
        rig.spin_until(lambda speed=speed: rig.values.get("speed_commanded") == f"{speed:.4f}", what="command")
        command_step = int(rig.values["speed_command_step"])
        rig.spin_until(lambda speed=speed: rig.values.get("speed_gait") == f"{speed:.4f}", what="gait")
        reached = int(rig.values["speed_gait_step"])
        rig.walk_to(reached + WALK_STEPS)
        first = rig.take_overs()[before]
        results.append((speed, command_step, first, reached, rig.history()))
    rig.stop()
    for speed, command_step, (first_step, first_speed), reached, history in results:
        # the first gait towards the command walks the step after the one the command arrived in
        assert first_step <= command_step + 1, (speed, command_step, first_step, rig.take_overs())
        steps_needed = math.ceil(abs(speed - first_speed) / MAX_CHANGE - 1e-9) + 1 if first_speed != speed else 1
        assert reached - command_step <= steps_needed + 1, (speed, command_step, reached, rig.take_overs())
        # per-step speed by the step count at the step's end: the step ending at reached + 1 walked the gait first
        settled = [history[k] for k in range(command_step + SETTLE_STEPS, reached + WALK_STEPS + 1) if k in history]
        assert len(settled) >= 3, (speed, command_step, reached, history)
        errors = [abs(v - speed) / speed for v in settled]
        within = sum(error <= SPEED_TOLERANCE for error in errors)
        assert within >= len(errors) - 1, (speed, command_step, [round(v, 3) for v in settled])
        assert statistics.median(errors) <= STEADY_TOLERANCE, (speed, command_step, [round(v, 3) for v in settled])
    assert int(rig.values["speed_blend_errors"]) == 0, rig.values


def test_bad_speed_commands_are_refused_or_clamped_counted_and_the_reference_stays_continuous(
        processes, graph, tmp_path):
    rig = Rig(processes, graph, tmp_path, "filter_reference:=command")
    second = rig.node.create_publisher(Twist, "/cmd_vel", 10)
    reference = []          # (stamp, positions, velocities) of controller/command
    rig.node.create_subscription(JointState, "/controller/command", lambda m: reference.append(
        (m.header.stamp.sec + m.header.stamp.nanosec * 1e-9, np.array(m.position), np.array(m.velocity))), SAMPLES)
    rig.walk_to(4)
    first_command = rig.node.get_clock().now().nanoseconds * 1e-9
    for value in (math.nan, math.inf, -math.inf):
        rig.command(value)
    turning = Twist()
    turning.linear.x, turning.angular.z = 0.5, 0.3
    rig.publisher.publish(turning)
    rig.spin_until(lambda: rig.values.get("cmd_vel_received") == "4", what="the first four commands")
    assert rig.values["cmd_vel_refused_non_finite"] == "3", rig.values
    assert rig.values["cmd_vel_ignored_components"] == "1" and rig.values["speed_commanded"] == "0.5000", rig.values
    rig.command(-5.0)          # far below the range: the slowest gait
    rig.spin_until(lambda: rig.values.get("speed_commanded") == rig.values.get("speed_range_low"), what="clamped")
    assert rig.values["cmd_vel_clamped"] == "1", rig.values
    flood = _Flood(rig, second)
    flood.start()
    rig.walk_to(rig.steps + 4)
    flood.stop()
    rig.command(0.55)                              # the latest finite command wins
    rig.spin_until(lambda: rig.values.get("speed_gait") == "0.5500", what="the last command's gait")
    rig.walk_to(int(rig.values["speed_gait_step"]) + 3)
    values = dict(rig.values)
    rig.stop()
    sent = 4 + 1 + flood.sent + 1
    # The node takes what its subscription queue (depth 10) holds when its executor runs: in a 1 kHz flood
    # DDS drops the older ones (here, with the publisher thread's 2000 publishes a second beside it, most
    # of them), never adds any; every one taken is counted once.
    counts = {key: int(values[f"cmd_vel_{key}"]) for key in ("received", "accepted", "refused_non_finite",
                                                             "superseded", "clamped")}
    assert 6 + 10 <= counts["received"] <= sent, (sent, values)
    assert counts["accepted"] + counts["refused_non_finite"] == counts["received"], values
    assert 3 <= counts["refused_non_finite"] <= 3 + flood.non_finite, values
    assert counts["superseded"] >= 5, values
    assert int(values["cmd_vel_publishers"]) == 2, values
    assert int(values["speed_blend_errors"]) == 0, values
    assert rig.history(), values
    before = _reference_jump([sample for sample in reference if sample[0] < first_command])
    after = _reference_jump([sample for sample in reference if sample[0] >= first_command])
    assert 0 < before <= MAX_REFERENCE_JUMP and 0 < after <= MAX_REFERENCE_JUMP, (before, after)


class _Flood:
    """Two publishers at once: one at 1 kHz alternating speeds (every hundredth a NaN), the test's own."""

    def __init__(self, rig, publisher):
        self.rig, self.publisher = rig, publisher
        self.sent = self.non_finite = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def start(self):
        self._thread.start()

    def stop(self):
        self._stop.set()
        self._thread.join(5.0)

    def _run(self):
        deadline = time.monotonic()
        while not self._stop.is_set():
            value = math.nan if self.sent % 100 == 99 else (0.4 if self.sent % 2 else 0.7)
            self.non_finite += math.isnan(value)
            self.rig.command(value, self.publisher)
            self.sent += 1
            if self.sent % 50 == 0:
                self.rig.command(0.5)
                self.sent += 1
            deadline += 0.001
            self._stop.wait(max(deadline - time.monotonic(), 0.0))


def _reference_jump(reference) -> float:
    """The largest change of a commanded joint position between consecutive ticks (samples 0.5-1.5 ms apart)
    that its commanded velocity does not account for: ``|p1 - p0 - (v0 + v1) dt / 2|``, rad."""
    worst = 0.0
    for (t0, p0, v0), (t1, p1, v1) in zip(reference, reference[1:], strict=False):
        dt = t1 - t0
        if 0.0005 <= dt <= 0.0015 and p0.size == p1.size == v0.size == v1.size and \
                np.all(np.isfinite(p0)) and np.all(np.isfinite(p1)):
            worst = max(worst, float(np.abs(p1 - p0 - (v0 + v1) * dt / 2).max()))
    return worst
