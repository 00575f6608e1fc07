"""Exact gaits for commanded speeds: the planner's solve replaces the speed library's blend when it arrives.

A blend of two library gaits is walked at once (a few ms); where the planner node's action server is
reachable, the controller also asks it for the gait of the commanded speed, at the library's weighting,
wearer and node count (the same NLP as the library's entries), and adds the answer to its library as an
entry (``SpeedGaits.with_gait``, after the checks every requested gait passes): from the next footstrike
the steps around that speed walk the exact solve and blends with it. One goal at a time, the latest
commanded speed next; a speed that is an entry already, or was solved or refused before, is not asked
again. Nothing here waits: goals, answers and refusals are callbacks of the node's executor, and a planner
that is not running costs one ``server_is_ready`` check per command.
"""

from __future__ import annotations

import time

from action_msgs.msg import GoalStatus
from rclpy.action import ActionClient

from hzd_core.gait import Gait
from hzd_core.gait_blend import SAME_SPEED, SpeedGaits
from hzd_interfaces.action import PlanGait as PlanGaitAction
from hzd_planner.conversions import msg_to_gait

SOLVE_TIME_LIMIT = 30.0         # s the planner may spend on one speed (AMBER: ~0.5 s, the exoskeleton ~5-15 s)
SUBJECT_FIELDS = ("height", "mass", "thigh_length", "shank_length")


def goal_for(gaits: SpeedGaits, speed: float) -> PlanGaitAction.Goal:
    """The planner goal that solves the library's NLP at ``speed``: the robot, weighting, node count, wearer
    and fixed step duration (if the entries share one) of the library's entry nearest ``speed``."""
    entry = gaits.nearest(speed)
    goal = PlanGaitAction.Goal()
    goal.robot, goal.speed, goal.time_limit = entry.robot, float(speed), SOLVE_TIME_LIMIT
    goal.w1, goal.w2 = float(entry.weights["w1"]), float(entry.weights["w2"])
    goal.num_nodes = int(entry.metrics.get("num_nodes") or 0)
    durations = {(gait.targets or {}).get("step_duration") for gait in gaits.gaits}
    if len(durations) == 1 and isinstance(next(iter(durations)), (int, float)):
        goal.step_duration = float(next(iter(durations)))
    subject = (entry.targets or {}).get("subject")
    if isinstance(subject, dict):
        for field in SUBJECT_FIELDS:
            setattr(goal, f"subject_{field}", float(subject.get(field) or 0.0))
    return goal


class ExactSpeedGaits:
    """The action client and what it did. ``library()`` gives the speed library in force (None: cmd_vel is
    off); ``adopt(gait)`` checks a solved gait and makes it an entry, returning None or the reason it was
    refused."""

    def __init__(self, node, action_name: str, library, adopt):
        self._node, self._library, self._adopt = node, library, adopt
        self._client = ActionClient(node, PlanGaitAction, action_name) if action_name else None
        self.action_name = action_name
        self.wanted: float | None = None
        self.in_flight: tuple[float, float] | None = None       # (speed, perf_counter at the send)
        self.asked: set[float] = set()
        self.counts = dict.fromkeys(("sent", "adopted", "refused", "failed", "unreachable"), 0)
        self.last_seconds = float("nan")
        self.last_error = ""

    def want(self, speed: float) -> None:
        """Ask for the exact gait of ``speed`` (after the goal in flight, if any) unless it is known."""
        gaits = self._library()
        if self._client is None or gaits is None or self._known(gaits, speed):
            return
        self.wanted = float(speed)
        self._send()

    def values(self) -> dict:
        state = "off (planner_action)" if self._client is None else (
            f"solving {self.in_flight[0]:.4f} m/s" if self.in_flight else "idle")
        return {"speed_exact": state, **{f"speed_exact_{key}": count for key, count in self.counts.items()},
                "speed_exact_last_s": f"{self.last_seconds:.3f}", "speed_exact_last_error": self.last_error}

    @staticmethod
    def _known_speed(speeds, speed: float) -> bool:
        return any(abs(v - speed) <= SAME_SPEED for v in speeds)

    def _known(self, gaits: SpeedGaits, speed: float) -> bool:
        return self._known_speed(gaits.speeds, speed) or self._known_speed(self.asked, speed)

    def _send(self) -> None:
        gaits = self._library()
        if self.in_flight is not None or self.wanted is None or gaits is None:
            return
        if not self._client.server_is_ready():
            self.counts["unreachable"] += 1
            self.wanted = None
            return
        speed, self.wanted = self.wanted, None
        self.asked.add(speed)
        self.in_flight = (speed, time.perf_counter())
        self.counts["sent"] += 1
        self._client.send_goal_async(goal_for(gaits, speed)).add_done_callback(self._on_goal_response)

    def _on_goal_response(self, future) -> None:
        handle = future.result()
        if handle is None or not handle.accepted:
            self._finish("failed", "the planner rejected the goal (busy)")
            return
        handle.get_result_async().add_done_callback(self._on_result)

    def _on_result(self, future) -> None:
        answer = future.result()
        result = answer.result
        if answer.status != GoalStatus.STATUS_SUCCEEDED or not result.success:
            self._finish("failed", f"the planner did not solve it: {result.message}")
            return
        try:
            gait: Gait = msg_to_gait(result.gait)
            error = self._adopt(gait)
        except (ValueError, RuntimeError) as exception:
            error = f"{type(exception).__name__}: {exception}"
        if error:
            self._finish("refused", error)
            return
        self._finish("adopted", "")

    def _finish(self, outcome: str, error: str) -> None:
        speed, start = self.in_flight
        self.in_flight = None
        self.counts[outcome] += 1
        self.last_seconds = time.perf_counter() - start
        if error:
            self.last_error = f"{speed:.4f} m/s: {error}"
            self._node.get_logger().warning(f"exact gait for {speed:.3f} m/s not used: {error}")
        else:
            self._node.get_logger().info(f"exact gait for {speed:.3f} m/s from the planner in "
                                         f"{self.last_seconds:.2f} s: an entry of the speed library from now on")
        self._send()
