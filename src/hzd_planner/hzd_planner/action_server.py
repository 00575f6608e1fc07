"""The ``plan_gait`` action of the planner node: a long solve as a goal, with feedback and cancel.

Each accepted goal is validated and looked up in the cache at once; a miss waits for one of the
``max_parallel_solves`` solver slots (feedback ``queued`` with its position), then runs in a solver
process of its own (spawn context, nothing of rclpy in it), so that a cancel can stop it: the process
is killed and the CPU is free within a second. Progress of the solve (IPOPT iteration, objective,
constraint violation) comes back as feedback. Goals beyond ``max_queued_solves`` are rejected at once.
"""

from __future__ import annotations

import itertools
import multiprocessing
import threading
import time

from rclpy.action import ActionServer, CancelResponse, GoalResponse
from rclpy.callback_groups import ReentrantCallbackGroup

from hzd_core.gait import Gait
from hzd_interfaces.action import PlanGait as PlanGaitAction
from hzd_planner.worker import solve_request

POLL = 0.1          # s between looks at a running goal's process, result and cancel request


def solve_into(fields: dict, request_id: str, progress_queue, connection) -> None:
    """Solver process body: one solve, its answer sent back through ``connection``."""
    connection.send(solve_request(fields, request_id, progress_queue))
    connection.close()


class PlanGaitActionServer:
    """Serves the action for ``node`` (a PlannerNode: its cache, validation, answers and progress queue)."""

    def __init__(self, node, *, parallel: int, queued: int):
        self.node = node
        self._slots = threading.Semaphore(max(1, parallel))
        self._queued_limit = max(1, queued)
        self._lock = threading.Lock()
        self._waiting: list[str] = []           # request ids waiting for a slot, oldest first
        self._goals: dict[str, object] = {}     # request id -> goal handle, for feedback
        self._started: dict[str, float] = {}
        self._processes: dict[str, multiprocessing.Process] = {}
        self._ids = itertools.count(1)
        self._context = multiprocessing.get_context("spawn")
        self.server = ActionServer(node, PlanGaitAction, "plan_gait", execute_callback=self._execute,
                                   goal_callback=self._on_goal, cancel_callback=lambda _: CancelResponse.ACCEPT,
                                   callback_group=ReentrantCallbackGroup())

    # ------------------------------------------------------------------ goals
    def _on_goal(self, goal) -> GoalResponse:
        with self._lock:
            busy = len(self._goals)
        if busy >= self._queued_limit:
            self.node.get_logger().warning(f"plan_gait goal rejected: {busy} goals queued or running")
            return GoalResponse.REJECT
        return GoalResponse.ACCEPT

    def _execute(self, goal_handle):
        from hzd_planner.node import cache_key_of, request_fields

        node, result, started = self.node, PlanGaitAction.Result(), time.monotonic()
        fields = request_fields(goal_handle.request)
        try:
            node._validate(fields)
        except ValueError as error:
            return self._end(goal_handle.abort, result, f"invalid request: {error}")
        key = cache_key_of(fields)
        cached = node._cache.get(key, expect=fields)
        if cached is not None:
            node._answer(result, cached, from_cache=True, note=f"from cache ({key})")
            goal_handle.succeed()
            return result
        request_id = f"{key}-goal{next(self._ids)}"
        with self._lock:
            self._goals[request_id] = goal_handle
            self._started[request_id] = time.monotonic()
            self._waiting.append(request_id)
        try:
            if not self._wait_for_slot(goal_handle, request_id):
                return self._end(goal_handle.canceled, result, "cancelled while queued")
            try:
                answer = self._run(goal_handle, request_id, fields)
            finally:
                self._slots.release()
        finally:
            with self._lock:
                self._goals.pop(request_id, None)
                self._started.pop(request_id, None)
                if request_id in self._waiting:
                    self._waiting.remove(request_id)
        if answer is None:
            return self._end(goal_handle.canceled, result, "cancelled: the solver process was stopped")
        if not answer["success"]:
            return self._end(goal_handle.abort, result, f"solve failed ({answer['status']}): {answer['message']}")
        gait = Gait.from_dict(answer["gait"])
        note = f"solved in {time.monotonic() - started:.2f} s ({answer['status']})"
        if node._cache.put(key, gait) is None:
            note += f"; not cached ({node._cache.last_write_error})"
        node._answer(result, gait, from_cache=False, note=note)
        goal_handle.succeed()
        return result

    def _wait_for_slot(self, goal_handle, request_id: str) -> bool:
        while not self._slots.acquire(timeout=POLL):
            if goal_handle.is_cancel_requested:
                return False
            self.feedback(request_id, "queued", 0, float("nan"), float("nan"))
        with self._lock:
            self._waiting.remove(request_id)
        return True

    def _run(self, goal_handle, request_id: str, fields: dict):
        """The solve in a process of its own; its answer, or None when the goal was cancelled."""
        receiving, sending = self._context.Pipe(duplex=False)
        process = self._context.Process(target=solve_into, name=f"hzd-solve-{request_id}", daemon=True,
                                        args=(fields, request_id, self.node._progress_queue, sending))
        self.feedback(request_id, "starting", 0, float("nan"), float("nan"))
        process.start()
        sending.close()
        with self._lock:
            self._processes[request_id] = process
        try:
            while True:
                if goal_handle.is_cancel_requested:
                    process.kill()
                    process.join(1.0)
                    return None
                if receiving.poll(POLL):
                    try:
                        return receiving.recv()
                    except EOFError:
                        pass
                if not process.is_alive() and not receiving.poll(0):
                    return {"success": False, "status": "worker_died",
                            "message": f"the solver process exited with code {process.exitcode}"}
        finally:
            with self._lock:
                self._processes.pop(request_id, None)
            if process.is_alive():
                process.kill()
            process.join(1.0)
            receiving.close()

    def _end(self, finish, result, message: str):
        result.success, result.message = False, message
        finish()
        self.node.get_logger().warning(f"plan_gait goal: {message}")
        return result

    # ------------------------------------------------------------------ feedback
    def feedback(self, request_id: str, state: str, iteration: int, objective: float, violation: float) -> bool:
        """Send feedback to the goal this request id belongs to; False if it is not one of ours."""
        with self._lock:
            goal_handle = self._goals.get(request_id)
            position = self._waiting.index(request_id) if request_id in self._waiting else 0
            started = self._started.get(request_id, time.monotonic())
        if goal_handle is None:
            return False
        feedback = PlanGaitAction.Feedback(state=state, queue_position=position, iteration=max(0, int(iteration)),
                                           objective=float(objective), constraint_violation=float(violation),
                                           elapsed=time.monotonic() - started)
        try:
            goal_handle.publish_feedback(feedback)
        except Exception:  # noqa: BLE001 -- a goal that just ended: its feedback is moot
            return True
        return True

    def close(self) -> None:
        """Stop every running solver process (the node is going away)."""
        with self._lock:
            processes = list(self._processes.values())
        for process in processes:
            process.kill()
        self.server.destroy()
