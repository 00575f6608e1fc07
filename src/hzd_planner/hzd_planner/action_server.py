"""The ``plan_gait`` action of the planner node: a long solve as a goal, with feedback and cancel.

Each accepted goal is validated and looked up in the cache at once; a miss waits for one of the
``max_parallel_solves`` solver slots (feedback ``queued`` with its position), then runs in a solver
process of its own (spawn context, nothing of rclpy in it), so that a cancel can stop it: the process
is killed and the CPU is free within a second. Progress of the solve (IPOPT iteration, objective,
constraint violation) comes back as feedback. Goals beyond ``max_queued_solves`` are rejected at once.

The solver processes are started ahead of their goals, one spare per slot (:class:`SpareSolver`):
a spare imports the planner and warms up (:func:`hzd_planner.worker.prewarm`) while it waits, so a
goal does not pay for a process start, imports and the NLP (about 1 s). A goal takes a spare; its
replacement is started when the goal's solve has ended (so that it does not compete with the solve
for the two cores), but not after a cancel: a cancel leaves the CPU idle, and the next goal then starts
a process of its own.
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
from hzd_planner.worker import serve_one

POLL = 0.1          # s between looks at a running goal's process, result and cancel request


class SpareSolver:
    """A solver process started before its goal: it warms up, then waits for one job (worker.serve_one)."""

    def __init__(self, context, progress_queue):
        job_receiver, self._jobs = context.Pipe(duplex=False)
        self.answers, answer_sender = context.Pipe(duplex=False)
        self.process = context.Process(target=serve_one, name="hzd-solver", daemon=True,
                                       args=(job_receiver, answer_sender, progress_queue))
        self.process.start()
        job_receiver.close()        # the child's ends: closed here so that EOF is seen when the other side dies
        answer_sender.close()

    def give(self, fields: dict, request_id: str) -> bool:
        """Hand it its job; False if the process is gone (it died while it waited)."""
        try:
            self._jobs.send((fields, request_id))
            return True
        except (BrokenPipeError, OSError):
            return False

    def stop(self) -> None:
        if self.process.is_alive():
            self.process.kill()
        self.process.join(1.0)
        for connection in (self._jobs, self.answers):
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
        self._spares: list[SpareSolver] = []
        self._spare_count = max(1, parallel)
        self._closed = False
        for _ in range(self._spare_count):
            self._spares.append(SpareSolver(self._context, node._progress_queue))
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

    def _take_spare(self) -> SpareSolver:
        """A spare (warm, or still warming up), or a new process when there is none."""
        with self._lock:
            spare = self._spares.pop(0) if self._spares else None
        if spare is None:
            spare = SpareSolver(self._context, self.node._progress_queue)
        return spare

    def _add_spare(self) -> None:
        with self._lock:
            if self._closed or len(self._spares) >= self._spare_count:
                return
        spare = SpareSolver(self._context, self.node._progress_queue)
        with self._lock:
            if not self._closed and len(self._spares) < self._spare_count:
                self._spares.append(spare)
                return
        spare.stop()

    def _run(self, goal_handle, request_id: str, fields: dict):
        """The solve in a process of its own; its answer, or None when the goal was cancelled."""
        self.feedback(request_id, "starting", 0, float("nan"), float("nan"))
        solver = self._take_spare()
        if not solver.give(fields, request_id):        # it died while it waited: start one for this goal
            solver.stop()
            solver = SpareSolver(self._context, self.node._progress_queue)
            solver.give(fields, request_id)
        process, receiving = solver.process, solver.answers
        with self._lock:
            self._processes[request_id] = process
        cancelled = False
        try:
            while True:
                if goal_handle.is_cancel_requested:
                    cancelled = True
                    process.kill()
                    process.join(1.0)
                    return None
                if receiving.poll(POLL):
                    try:
                        return receiving.recv()
                    except EOFError:       # the process is gone without an answer: it can never come
                        process.join(1.0)
                        return self._died(process)
                if not process.is_alive() and not receiving.poll(0):
                    return self._died(process)
        finally:
            with self._lock:
                self._processes.pop(request_id, None)
            solver.stop()
            if not cancelled:      # the next goal's process warms up while this answer goes out
                threading.Thread(target=self._add_spare, name="spare-solver", daemon=True).start()

    @staticmethod
    def _died(process) -> dict:
        return {"success": False, "status": "worker_died",
                "message": f"the solver process exited with code {process.exitcode}"}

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
        """Stop every running and spare solver process (the node is going away)."""
        with self._lock:
            self._closed = True
            processes = list(self._processes.values())
            spares, self._spares = self._spares, []
        for process in processes:
            process.kill()
        for spare in spares:
            spare.stop()
        self.server.destroy()
