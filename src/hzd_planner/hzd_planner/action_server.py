"""The ``plan_gait`` action of the planner node: a long solve as a goal, with feedback and cancel.

Every goal is answered at once, whatever the load. The goal callback only decides: it validates the
request, looks it up in the cache and, when it needs a solve, takes a place in the node's
:class:`SolveBudget` (``max_queued_solves``: solves queued or running, the service's included) or rejects
the goal. An invalid request or a cache hit is then answered by an execute callback that returns at once.

A goal that needs a solve waits in a queue that holds no thread: :meth:`PlanGaitActionServer._dispatch`,
a thread of the server's own, starts the oldest when one of the ``max_parallel_solves`` solver slots is
free (only then does its execute callback run, in an executor thread, for the solve), ends a goal cancelled
while it waits, and tells each waiting goal its place (feedback ``queued``). Waiting is not an ``async``
execute callback either: rclpy's executor resumes a pending coroutine at every turn of its loop
(``Executor._wait_for_ready_callbacks``), so a hundred waiting goals would keep a CPU busy.

A running goal's solve runs in a solver process of its own (spawn context, nothing of rclpy in it), so
that a cancel can stop it: the process is killed and the CPU is free within a second. Progress of the
solve (IPOPT iteration, objective, constraint violation) comes back as feedback.

The solver processes are started ahead of their goals, one spare per slot (:class:`SpareSolver`):
a spare imports the planner and warms up (:func:`hzd_planner.worker.prewarm`) while it waits, so a
goal does not pay for a process start, imports and the NLP (about 1 s). A goal takes a spare; its
replacement is started when the goal's solve has ended (so that it does not compete with the solve
for the two cores), but not after a cancel: a cancel leaves the CPU idle, and the next goal then starts
a process of its own.
"""

from __future__ import annotations

import functools
import itertools
import multiprocessing
import threading
import time
from collections import deque
from dataclasses import dataclass, field

from rclpy.action import ActionServer, CancelResponse, GoalResponse
from rclpy.callback_groups import ReentrantCallbackGroup

from hzd_core.gait import Gait
from hzd_interfaces.action import PlanGait as PlanGaitAction
from hzd_planner.plan_requests import PLANNER_BUSY, SERVICE_QOS, cache_key_of, checked_request
from hzd_planner.worker import serve_one

POLL = 0.1                  # s between looks at a running goal's process, result and cancel request
QUEUE_POLL = 0.05           # s between looks at waiting goals for a cancel (a goal is marked cancelled
#                             only after the cancel callback has returned, so the callback cannot end it)
QUEUED_FEEDBACK_EVERY = 1.0     # s: a waiting goal hears its place at least this often
HANDOVER_TIMEOUT = 10.0     # s after which a place taken by a goal rclpy never handed over is freed (its
#                             client went away before the answer: rclpy then drops the goal silently)


class SolveBudget:
    """Places for solves queued or running (``max_queued_solves``), shared by the action and the service."""

    def __init__(self, limit: int):
        self.limit = limit
        self._taken = 0
        self._lock = threading.Lock()

    @property
    def taken(self) -> int:
        return self._taken

    def take(self) -> bool:
        """One place, or False when all are taken."""
        with self._lock:
            if self._taken >= self.limit:
                return False
            self._taken += 1
            return True

    def give_back(self) -> None:
        with self._lock:
            self._taken = max(0, self._taken - 1)

    def describe(self) -> str:
        return f"{self._taken} solves running or queued (max_queued_solves {self.limit})"


@dataclass
class Plan:
    """What the goal callback found out about a goal: an answer at once (a refusal, a cached gait) or a solve."""

    fields: dict
    key: str = ""
    refusal: str = ""
    cached: Gait | None = None
    placed: bool = False                 # holds a place in the budget
    made: float = field(default_factory=time.monotonic)

    @property
    def needs_solve(self) -> bool:
        return not self.refusal and self.cached is None


@dataclass
class Waiting:
    """An accepted goal that needs a solve, from its acceptance to the end of its solve."""

    goal_handle: object
    plan: Plan
    request_id: str
    accepted: float = field(default_factory=time.monotonic)
    place: int = -1                      # the queue place it was last told
    told: float = 0.0


class SpareSolver:
    """A solver process started before its goal: it warms up, then waits for one job (worker.serve_one)."""

    def __init__(self, context, progress_queue, robot_files=()):
        job_receiver, self._jobs = context.Pipe(duplex=False)
        self.answers, answer_sender = context.Pipe(duplex=False)
        self.process = context.Process(target=serve_one, name="hzd-solver", daemon=True,
                                       args=(job_receiver, answer_sender, progress_queue, tuple(robot_files)))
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
    """Serves the action on ``node``: ``cache`` (GaitCache), ``answer(result, gait, from_cache=, note=)`` fills
    a result and publishes the gait, ``budget`` is shared with the service, solver progress goes to
    ``progress_queue``."""

    def __init__(self, node, *, cache, answer, budget: SolveBudget, progress_queue, parallel: int,
                 robot_files=()):
        self.node, self._cache, self._answer, self._budget = node, cache, answer, budget
        self._progress_queue = progress_queue
        self._parallel = max(1, parallel)
        self._changed = threading.Condition()
        self._handovers: dict[int, tuple] = {}      # id(goal message) -> (the message, its Plan)
        self._waiting: deque[Waiting] = deque()
        self._running: dict[str, Waiting] = {}      # request id -> goal, while its solve runs
        self._processes: dict[str, multiprocessing.Process] = {}
        self._ids = itertools.count(1)
        self._context = multiprocessing.get_context("spawn")
        self._robot_files = tuple(robot_files)
        self._spares = [self._new_spare() for _ in range(self._parallel)]
        self._closed = False
        self.server = ActionServer(
            node, PlanGaitAction, "plan_gait", execute_callback=self._unplanned, goal_callback=self._on_goal,
            handle_accepted_callback=self._on_accepted, cancel_callback=lambda _: CancelResponse.ACCEPT,
            callback_group=ReentrantCallbackGroup(), goal_service_qos_profile=SERVICE_QOS,
            cancel_service_qos_profile=SERVICE_QOS, result_service_qos_profile=SERVICE_QOS)
        self._dispatcher = threading.Thread(target=self._dispatch, name="plan-gait-goals", daemon=True)
        self._dispatcher.start()

    # ------------------------------------------------------------------ accept or reject, at once
    def _plan(self, goal) -> Plan:
        fields, refusal = checked_request(goal)
        if refusal:
            return Plan(fields, refusal=refusal)
        key = cache_key_of(fields)
        return Plan(fields, key, cached=self._cache.get(key, expect=fields))

    def _on_goal(self, goal) -> GoalResponse:
        plan = self._plan(goal)
        with self._changed:
            self._free_lost_handovers()
            if plan.needs_solve:
                if not self._budget.take():
                    self.node.get_logger().warning(f"plan_gait goal rejected: {self._budget.describe()}")
                    return GoalResponse.REJECT
                plan.placed = True
            self._handovers[id(goal)] = (goal, plan)      # the message kept: its id stays unique meanwhile
        return GoalResponse.ACCEPT

    def _free_lost_handovers(self) -> None:
        now = time.monotonic()
        for number, (_, plan) in list(self._handovers.items()):
            if now - plan.made > HANDOVER_TIMEOUT:
                del self._handovers[number]
                if plan.placed:
                    self._budget.give_back()

    def _on_accepted(self, goal_handle) -> None:
        with self._changed:
            _, plan = self._handovers.pop(id(goal_handle.request), (None, None))
        if plan is None:            # freed as lost before rclpy handed it over: plan it again
            plan = self._plan(goal_handle.request)
            if plan.needs_solve and not self._budget.take():
                plan.refusal = f"{PLANNER_BUSY}: {self._budget.describe()}"
        if not plan.needs_solve:
            goal_handle.execute(functools.partial(self._answer_at_once, plan))
            return
        with self._changed:
            self._waiting.append(Waiting(goal_handle, plan, f"{plan.key}-goal{next(self._ids)}"))
            self._changed.notify_all()

    def _answer_at_once(self, plan: Plan, goal_handle):
        result = PlanGaitAction.Result()
        if plan.refusal:
            return self._end(goal_handle.abort, result, plan.refusal)
        self._answer(result, plan.cached, from_cache=True, note=f"from cache ({plan.key})")
        goal_handle.succeed()
        return result

    def _unplanned(self, goal_handle):
        """Execute callback of a goal this server did not schedule (none: each gets its own callback)."""
        return self._end(goal_handle.abort, PlanGaitAction.Result(), "not scheduled by the planner")

    # ------------------------------------------------------------------ the queue
    def _dispatch(self) -> None:
        """Start waiting goals as slots free up, end the cancelled ones, tell the others their place."""
        while True:
            with self._changed:
                if self._closed:
                    return
                self._changed.wait(QUEUE_POLL if self._waiting else None)
                if self._closed:
                    return
                gone = [waiting for waiting in self._waiting
                        if waiting.goal_handle.is_cancel_requested or not waiting.goal_handle.is_active]
                for waiting in gone:
                    self._waiting.remove(waiting)
                starting = []
                while self._waiting and len(self._running) < self._parallel:
                    waiting = self._waiting.popleft()
                    self._running[waiting.request_id] = waiting
                    starting.append(waiting)
                told = self._places_to_tell()
            for waiting in gone:
                self._guarded(self._end_waiting, waiting)
            for waiting in starting:
                self._guarded(self._start, waiting)
            for waiting, place in told:
                self._publish_feedback(waiting, "queued", place, 0, float("nan"), float("nan"))

    def _guarded(self, step, waiting: Waiting) -> None:
        """``step(waiting)``; a failure (the node's context going down under it at shutdown) is logged, and the
        goal's place given back, instead of ending the dispatcher."""
        try:
            step(waiting)
        except Exception as error:  # noqa: BLE001 -- see above
            with self._changed:
                started = self._running.pop(waiting.request_id, None) is not None
            if started:
                self._budget.give_back()
            if not self._closed:
                self.node.get_logger().error(f"plan_gait goal {waiting.request_id}: {type(error).__name__}: {error}")

    def _start(self, waiting: Waiting) -> None:
        waiting.goal_handle.execute(functools.partial(self._solve, waiting))

    def _places_to_tell(self) -> list:
        now, told = time.monotonic(), []
        for place, waiting in enumerate(self._waiting):
            if place != waiting.place or now - waiting.told >= QUEUED_FEEDBACK_EVERY:
                waiting.place, waiting.told = place, now
                told.append((waiting, place))
        return told

    def _end_waiting(self, waiting: Waiting) -> None:
        """A goal that left the queue without a solve: cancelled (answered so), or dropped by rclpy."""
        self._budget.give_back()
        if waiting.goal_handle.is_cancel_requested:
            waiting.goal_handle.execute(functools.partial(self._cancelled_while_queued))

    def _cancelled_while_queued(self, goal_handle):
        return self._end(goal_handle.canceled, PlanGaitAction.Result(), "cancelled while queued")

    # ------------------------------------------------------------------ the solve
    def _solve(self, waiting: Waiting, goal_handle):
        """Execute callback of a goal whose solve starts now (its slot is taken)."""
        try:
            return self._solved(waiting, goal_handle)
        finally:
            with self._changed:
                self._running.pop(waiting.request_id, None)
                self._changed.notify_all()
            self._budget.give_back()

    def _solved(self, waiting: Waiting, goal_handle):
        result, plan = PlanGaitAction.Result(), waiting.plan
        if goal_handle.is_cancel_requested:
            return self._end(goal_handle.canceled, result, "cancelled while queued")
        cached = self._cache.get(plan.key, expect=plan.fields)     # an earlier goal may have solved the same gait
        if cached is not None:
            self._answer(result, cached, from_cache=True, note=f"from cache ({plan.key})")
            goal_handle.succeed()
            return result
        answer = self._run(goal_handle, waiting.request_id, plan.fields)
        if answer is None:
            return self._end(goal_handle.canceled, result, "cancelled: the solver process was stopped")
        if not answer["success"]:
            return self._end(goal_handle.abort, result, f"solve failed ({answer['status']}): {answer['message']}")
        try:
            gait = Gait.from_dict(answer["gait"])
        except ValueError as error:                   # the solver's own output failed validation
            return self._end(goal_handle.abort, result, f"solved gait refused: {error}")
        note = f"solved in {time.monotonic() - waiting.accepted:.2f} s since accepted ({answer['status']})"
        if self._cache.put(plan.key, gait) is None:
            note += f"; not cached ({self._cache.last_write_error})"
        self._answer(result, gait, from_cache=False, note=note)
        goal_handle.succeed()
        return result

    def _new_spare(self) -> SpareSolver:
        return SpareSolver(self._context, self._progress_queue, self._robot_files)

    def _take_spare(self) -> SpareSolver:
        """A spare (warm, or still warming up), or a new process when there is none."""
        with self._changed:
            spare = self._spares.pop(0) if self._spares else None
        if spare is None:
            spare = self._new_spare()
        return spare

    def _add_spare(self) -> None:
        with self._changed:
            if self._closed or len(self._spares) >= self._parallel:
                return
        spare = self._new_spare()
        with self._changed:
            if not self._closed and len(self._spares) < self._parallel:
                self._spares.append(spare)
                return
        spare.stop()

    def _run(self, goal_handle, request_id: str, fields: dict):
        """The solve in a process of its own; its answer, or None when the goal was cancelled."""
        self.feedback(request_id, "starting", 0, float("nan"), float("nan"))
        solver = self._take_spare()
        if not solver.give(fields, request_id):        # it died while it waited: start one for this goal
            solver.stop()
            solver = self._new_spare()
            solver.give(fields, request_id)
        process, receiving = solver.process, solver.answers
        with self._changed:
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
            with self._changed:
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
        """Send feedback to the running goal this request id belongs to; False if it is not one of ours."""
        with self._changed:
            waiting = self._running.get(request_id)
        if waiting is None:
            return False
        self._publish_feedback(waiting, state, 0, iteration, objective, violation)
        return True

    @staticmethod
    def _publish_feedback(waiting: Waiting, state: str, place: int, iteration, objective, violation) -> None:
        feedback = PlanGaitAction.Feedback(state=state, queue_position=place, iteration=max(0, int(iteration)),
                                           objective=float(objective), constraint_violation=float(violation),
                                           elapsed=time.monotonic() - waiting.accepted)
        try:
            waiting.goal_handle.publish_feedback(feedback)
        except Exception:  # noqa: BLE001 -- a goal that just ended, or the node going away: its feedback is moot
            pass

    def close(self) -> None:
        """Stop the dispatcher and every running and spare solver process (the node is going away)."""
        with self._changed:
            self._closed = True
            self._changed.notify_all()
            processes = list(self._processes.values())
            spares, self._spares = self._spares, []
        self._dispatcher.join(2.0)
        for process in processes:
            process.kill()
        for spare in spares:
            spare.stop()
        self.server.destroy()
