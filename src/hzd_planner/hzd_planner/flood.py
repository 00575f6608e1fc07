"""A flood of ``plan_gait`` goals from several client processes at once, and how long each answer took.

The load the planner must answer whatever it is: each client sends its share of distinct AMBER goals in
one burst (all clients released together), cancels every ``cancel_every``-th goal it got accepted as soon
as it is accepted, and makes a service call (an invalid request, answered without a solve) after every
``service_every``-th goal. It records the time from sending each goal to its accept or reject, from each
cancel to its response and to the goal's CANCELED result, and of each service call; and whether every
accepted goal got a result. ``benchmarks/bench_planner_flood.py`` reports the figures and
``tests/test_planner_action.py`` checks that nothing went unanswered.
"""

from __future__ import annotations

import multiprocessing
import time
from dataclasses import dataclass, field

import rclpy
from action_msgs.msg import GoalStatus
from rclpy.action import ActionClient
from rclpy.node import Node

from hzd_core.robots import DEFAULT_ROBOT
from hzd_interfaces.action import PlanGait as PlanGaitAction
from hzd_interfaces.srv import PlanGait
from hzd_planner.plan_requests import SERVICE_QOS

SETTLE = 30.0               # s a client waits for the server and the others before the burst


@dataclass
class FloodSettings:
    goals_per_client: int = 20
    cancel_every: int = 2           # of the accepted goals, this client's 1st, (1 + n)th, ... are cancelled
    service_every: int = 5          # a service call after every n-th goal sent
    time_limit: float = 60.0        # each goal's solver time limit, s
    hang_after: float = 300.0       # s after the burst at which a client stops waiting (a hang, reported)
    action: str = "plan_gait"


@dataclass
class ClientRecord:
    """One client's measurements (seconds) and what it never got."""

    answers: list = field(default_factory=list)        # (seconds to accept or reject, accepted)
    cancels: list = field(default_factory=list)        # seconds from cancel to its response
    cancel_results: list = field(default_factory=list)  # seconds from cancel to the goal's result
    services: list = field(default_factory=list)       # seconds for a service call's answer
    statuses: list = field(default_factory=list)       # final GoalStatus of each accepted goal
    unanswered_goals: int = 0
    missing_results: int = 0
    unanswered_services: int = 0
    error: str = ""


def flood_goal(number: int, time_limit: float) -> PlanGaitAction.Goal:
    """The ``number``-th goal of a flood: AMBER, each weighting its own (no two share a cache entry)."""
    return PlanGaitAction.Goal(robot=DEFAULT_ROBOT, w1=1.0, w2=0.05 + 0.0137 * number, time_limit=time_limit)


def flood(clients: int, settings: FloodSettings) -> list[ClientRecord]:
    """Run ``clients`` client processes against the planner on this ROS domain; their records."""
    context = multiprocessing.get_context("spawn")       # a fresh process: its own rclpy context, no DDS fork
    start = context.Barrier(clients)
    records = context.Queue()
    workers = [context.Process(target=_client, args=(index, clients, settings, start, records), daemon=True)
               for index in range(clients)]
    for worker in workers:
        worker.start()
    collected = []
    for _ in workers:
        try:
            collected.append(records.get(timeout=SETTLE + settings.hang_after + 60.0))
        except Exception:  # noqa: BLE001 -- queue.Empty: a client that never reported counts as hung
            collected.append(ClientRecord(error="the client process never reported"))
    for worker in workers:
        worker.join(5.0)
        if worker.is_alive():
            worker.kill()
    return collected


def _client(index: int, clients: int, settings: FloodSettings, start, records) -> None:
    rclpy.init()
    node = Node(f"plan_gait_flood_{index}")
    record = ClientRecord()
    try:
        _flood_from(node, index, clients, settings, start, record)
    except Exception as error:  # noqa: BLE001 -- reported to the parent, which fails on it
        record.error = f"{type(error).__name__}: {error}"
    finally:
        records.put(record)
        node.destroy_node()
        rclpy.try_shutdown()


def _flood_from(node, index: int, clients: int, settings: FloodSettings, start, record: ClientRecord) -> None:
    action = ActionClient(node, PlanGaitAction, settings.action, goal_service_qos_profile=SERVICE_QOS,
                          result_service_qos_profile=SERVICE_QOS, cancel_service_qos_profile=SERVICE_QOS)
    service = node.create_client(PlanGait, settings.action, qos_profile=SERVICE_QOS)
    if not (action.wait_for_server(timeout_sec=SETTLE) and service.wait_for_service(timeout_sec=SETTLE)):
        raise TimeoutError(f"no {settings.action} action server and service after {SETTLE:.0f} s")
    start.wait(SETTLE)
    pending, calls = [], []
    for number in range(settings.goals_per_client):
        goal = flood_goal(index + clients * number, settings.time_limit)
        pending.append((time.monotonic(), action.send_goal_async(goal)))
        if (number + 1) % settings.service_every == 0:
            calls.append((time.monotonic(), service.call_async(PlanGait.Request(robot="cassie", time_limit=1.0))))
    deadline = time.monotonic() + settings.hang_after
    _Watch(node, record, settings).run(pending, calls, deadline)


class _Watch:
    """Spins one client's node until every goal, cancel, result and service call is answered, or the deadline."""

    def __init__(self, node, record: ClientRecord, settings: FloodSettings):
        self.node, self.record, self.settings = node, record, settings
        self.accepted = 0
        self.cancels: list = []          # (sent at, cancel future, goal handle)
        self.results: list = []          # (goal handle, result future, cancelled at or None)

    def run(self, pending: list, calls: list, deadline: float) -> None:
        while time.monotonic() < deadline and (pending or calls or self.cancels or self.results):
            rclpy.spin_once(self.node, timeout_sec=0.01)
            pending = [item for item in pending if not self._goal_answered(*item)]
            calls = [item for item in calls if not self._service_answered(*item)]
            self.cancels = [item for item in self.cancels if not self._cancel_answered(*item)]
            self.results = [item for item in self.results if not self._result_in(*item)]
        self.record.unanswered_goals = len(pending)
        self.record.unanswered_services = len(calls)
        self.record.missing_results = len(self.results) + len(self.cancels)

    def _goal_answered(self, sent: float, future) -> bool:
        if not future.done():
            return False
        handle = future.result()
        self.record.answers.append((time.monotonic() - sent, handle.accepted))
        if handle.accepted:
            cancelled_at = None
            if self.accepted % self.settings.cancel_every == 0:
                cancelled_at = time.monotonic()
                self.cancels.append((cancelled_at, handle.cancel_goal_async(), handle))
            self.accepted += 1
            self.results.append((handle, handle.get_result_async(), cancelled_at))
        return True

    def _service_answered(self, sent: float, future) -> bool:
        if future.done():
            self.record.services.append(time.monotonic() - sent)
        return future.done()

    def _cancel_answered(self, sent: float, future, _handle) -> bool:
        if future.done():
            self.record.cancels.append(time.monotonic() - sent)
        return future.done()

    def _result_in(self, _handle, future, cancelled_at) -> bool:
        if not future.done():
            return False
        status = future.result().status
        self.record.statuses.append(status)
        if cancelled_at is not None and status == GoalStatus.STATUS_CANCELED:
            self.record.cancel_results.append(time.monotonic() - cancelled_at)
        return True


def summary(records: list[ClientRecord]) -> dict:
    """The figures of a flood: counts, and the slowest and median of each latency (s)."""
    answers = [seconds for record in records for seconds, _ in record.answers]
    accepted = sum(accepted for record in records for _, accepted in record.answers)
    statuses = [status for record in records for status in record.statuses]

    def slowest(values):
        return max(values) if values else float("nan")

    def median(values):
        return sorted(values)[len(values) // 2] if values else float("nan")

    lists = {name: [value for record in records for value in getattr(record, name)]
             for name in ("cancels", "cancel_results", "services")}
    return {
        "goals": len(answers), "accepted": accepted, "rejected": len(answers) - accepted,
        "succeeded": statuses.count(GoalStatus.STATUS_SUCCEEDED),
        "canceled": statuses.count(GoalStatus.STATUS_CANCELED), "aborted": statuses.count(GoalStatus.STATUS_ABORTED),
        "unanswered_goals": sum(record.unanswered_goals for record in records),
        "missing_results": sum(record.missing_results for record in records),
        "unanswered_services": sum(record.unanswered_services for record in records),
        "errors": [record.error for record in records if record.error],
        "slowest_answer": slowest(answers), "median_answer": median(answers),
        "slowest_cancel": slowest(lists["cancels"]), "median_cancel": median(lists["cancels"]),
        "slowest_cancel_result": slowest(lists["cancel_results"]),
        "slowest_service": slowest(lists["services"]), "service_calls": len(lists["services"]),
        "cancels": len(lists["cancels"]),
    }
