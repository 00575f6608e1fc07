"""Walking on command: AMBER-3M in MuJoCo (controller_node + amber_driver sim_board) steered by cmd_vel.

A probe node publishes forward speed commands while the robot walks; the controller's own /diagnostics say
when each command arrived (``speed_command_step``), at which footstrike the gait for it took over
(``speed_gait_step``) and the measured mean hip speed of every step (``speed_step_history``, from the
controller's state). Bad commands (NaN, inf, far beyond the range, a 1 kHz flood, two publishers) must be
refused or clamped and counted, and the joint reference (``controller/command``) must stay continuous.
"""

from __future__ import annotations

import math
import threading
import time

import numpy as np
from geometry_msgs.msg import Twist
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from speed_rig import SpeedRig, check_profile, walk_profile
from std_msgs.msg import Float64
from support import REPO, start_planner, start_walking_amber

from hzd_core.trajopt import speed_library

SAMPLES = QoSProfile(depth=100, reliability=ReliabilityPolicy.BEST_EFFORT)
GAIT = REPO / "docs" / "results" / "gaits" / "amber3m_w1_1_w2_1.yaml"      # walks 0.377 m/s
# The demo's 50 ms limit tripped in 3 of 8 runs here with the machine's two cores shared (load 5): stalls of
# 51-105 ms, before and during the flood alike. These tests measure speed commands, not the host's timing
# (as test_two_robots), so they allow 100 ms, the most the controller takes (a full run here once saw a state
# 101 ms old).
STALE_TIMEOUT = "0.1"
EXACT_SPEED = 0.57                  # m/s: between the library's 0.55 and 0.6 m/s entries
PROFILE = (0.45, 0.6, 0.45)         # m/s; 0.6 - 0.45 is more than one step's change: two steps to reach it
MAX_CHANGE = 0.1                    # m/s per step (the default)
WALK_STEPS = 10                     # steps walked at each commanded speed once its gait is in force
# The hip's mean speed over a step, against the command. A gait switch leaves the robot on the old gait's
# orbit, and the new one attracts it at the zero dynamics' rate (about 0.65 of the speed error left after
# each step): the gait of the command alone was within 5 % only 5-6 steps after the command. The controller's
# step-to-step regulator (gait_blend.SpeedRegulator) walks a corrected gait instead, so that the third step
# under the new gaits (the first takes over at the footstrike after the command's step) and every later one
# is within 5 %. One step in the window may miss: with the host's two cores loaded (load 6-7) a late tick
# makes the robot stumble now and then (one step at 0.357 m/s of 0.45 in 1 run of 6 before the regulator).
SPEED_TOLERANCE = 0.05
SETTLE_STEPS = 3                # steps walked under the new gaits, the first from first_step + 1
STEADY_TOLERANCE = 0.035
# The largest change of a commanded joint position from one tick to the next that the commanded velocity does
# not account for (rad), with the post-impact blend starting from the last command (filter_reference
# command; the default, actual, restarts each step from the measured joints by design). Measured 4.7-5.1e-3
# on the fixed gait (the velocity's jump at impact over half a tick) and 5.9-7.5e-3 through bad commands and
# the flood; a switch between gaits 0.1 m/s apart without the blend jumps 0.027-0.083 rad at tau = 0.
MAX_REFERENCE_JUMP = 0.015


def amber_rig(processes, graph, tmp_path, *parameters) -> SpeedRig:
    """controller_node and sim_board walking, and what the probe node sees of them."""
    controller, board = start_walking_amber(
        processes, tmp_path, "diagnostics_rate:=10.0", f"max_speed_change_per_step:={MAX_CHANGE}", *parameters,
        stale_timeout=STALE_TIMEOUT, gait=GAIT)
    # the hip stayed up: nothing fell
    return SpeedRig(controller, board, tmp_path / "sim.json", graph,
                    upright=lambda summary: summary["driven_pose"]["q"][1] > 0.75)


def test_speed_commands_take_over_at_the_next_footstrike_and_the_robot_walks_them(processes, graph, tmp_path):
    rig = amber_rig(processes, graph, tmp_path)
    rig.walk_to(3)
    assert rig.values["speed_library"].startswith(str(REPO)), rig.values["speed_library"]
    assert rig.values["speed_step_carry"] == "0.65", rig.values          # AMBER-3M's measured carry-over
    results = walk_profile(rig, PROFILE, WALK_STEPS)
    rig.stop()
    check_profile(rig, results, max_change=MAX_CHANGE, walk_steps=WALK_STEPS, settle_steps=SETTLE_STEPS,
                  tolerance=SPEED_TOLERANCE, steady_tolerance=STEADY_TOLERANCE)


def test_bad_speed_commands_are_refused_or_clamped_counted_and_the_reference_stays_continuous(
        processes, graph, tmp_path):
    rig = amber_rig(processes, graph, tmp_path, "filter_reference:=command")
    second = rig.node.create_publisher(Twist, "/cmd_vel", 10)
    steps = rig.node.create_publisher(Float64, "/cmd_step_length", 10)     # matched long before it publishes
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
    # the step length goes on another topic, which the node may take before the flood's last speeds: wait until
    # they are in (the node's count of cmd_vel messages stands still over three diagnostics)
    stopped = len(rig.records)
    rig.spin_until(lambda: _count_settled(rig.records[stopped:]), what="the flood's last commands taken")
    rig.spin_until(lambda: steps.get_subscription_count() > 0, what="cmd_step_length matched")
    library = speed_library.load_speed_gaits("amber3m")
    step_0_55 = next(gait.metrics["step_length"] for gait in library if gait.targets["speed"] == 0.55)
    steps.publish(Float64(data=math.nan))          # refused, counted
    steps.publish(Float64(data=step_0_55))  # the latest finite command wins: the 0.55 m/s gait's step
    # the flood's last 0.5 m/s may already have chosen the 0.55 m/s gait: wait for the step command itself
    rig.spin_until(lambda: rig.values.get("step_length_commanded") == f"{step_0_55:.4f}",
                   what="the step length command")
    rig.spin_until(lambda: rig.values.get("speed_gait") == "0.5500", what="the last command's gait")
    rig.walk_to(int(rig.values["speed_gait_step"]) + 3)
    values = dict(rig.values)
    rig.stop()
    sent = 4 + 1 + flood.sent + 2
    # The node takes what its subscription queue (depth 10) holds when its executor runs: in a 1 kHz flood
    # DDS drops the older ones (here, with the publisher thread's 2000 publishes a second beside it, most
    # of them), never adds any; every one taken is counted once.
    counts = {key: int(values[f"cmd_vel_{key}"]) for key in ("received", "accepted", "refused_non_finite",
                                                             "superseded", "clamped")}
    assert 6 + 10 <= counts["received"] <= sent, (sent, values)
    assert counts["accepted"] + counts["refused_non_finite"] == counts["received"], values
    assert 4 <= counts["refused_non_finite"] <= 4 + flood.non_finite, values
    assert counts["superseded"] >= 5, values
    assert int(values["cmd_vel_publishers"]) == 2, values
    assert int(values["speed_blend_errors"]) == 0, values
    assert rig.history(), values
    before = _reference_jump([sample for sample in reference if sample[0] < first_command])
    after = _reference_jump([sample for sample in reference if sample[0] >= first_command])
    assert 0 < before <= MAX_REFERENCE_JUMP and 0 < after <= MAX_REFERENCE_JUMP, (before, after)


def test_a_speed_between_entries_walks_the_planners_exact_gait_once_it_arrives(processes, graph, tmp_path):
    """The blend at once, the planner's solve for the speed as a library entry when it comes, walked from
    the next footstrike; a speed that is an entry already is not asked for."""
    start_planner(processes, tmp_path)
    rig = amber_rig(processes, graph, tmp_path)
    rig.walk_to(3)
    assert rig.values["speed_exact"] == "idle", rig.values
    rig.command(0.6)                                    # an entry: nothing to solve
    rig.spin_until(lambda: rig.values.get("speed_gait") == "0.6000", what="the 0.6 m/s entry")
    assert rig.values["speed_exact_sent"] == "0", rig.values
    rig.command(EXACT_SPEED)
    rig.spin_until(lambda: rig.values.get("speed_gait") == f"{EXACT_SPEED:.4f}", what="the blend")
    assert rig.values["speed_gait_source"] == "blend" or rig.values["speed_exact_adopted"] == "1", rig.values
    rig.spin_until(lambda: rig.values.get("speed_exact_adopted") == "1", what="the exact gait")
    adopted_at = rig.steps
    rig.spin_until(lambda: rig.steps >= adopted_at + 2 and rig.values.get("speed_gait_source") == "entry" and
                   rig.values.get("speed_gait_walked") == f"{EXACT_SPEED:.4f}", what="the exact gait walked")
    rig.walk_to(rig.steps + 3)
    values = dict(rig.values)
    rig.stop()
    assert values["speed_exact_sent"] == "1" and values["speed_exact_refused"] == "0", values
    assert values["speed_exact_failed"] == "0" and values["speed_exact_unreachable"] == "0", values
    print(f"exact {EXACT_SPEED} m/s gait adopted {values['speed_exact_last_s']} s after the command")


def _count_settled(records, repeats: int = 3) -> bool:
    """Whether the last ``repeats`` diagnostics of ``records`` give the same count of cmd_vel messages received."""
    counts = [record.get("cmd_vel_received") for record in records[-repeats:]]
    return len(counts) == repeats and len(set(counts)) == 1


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
