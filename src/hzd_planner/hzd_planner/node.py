"""The planner node: serves robust HZD gaits over the ``plan_gait`` service and action.

Thin over hzd_core.planning. Every request is validated and answered (a bad request gets
success=False and a message that says what to fix); solves run in worker processes so the
node keeps answering (cache hits, bad requests, other solves) while IPOPT works; solved gaits
are cached on disk by request content; progress is published on ``~/progress``; the last gait
served is latched on ``~/gait``. The worker processes start with the node and warm up before the
first request (hzd_planner.worker.prewarm: the AMBER NLP from its disk cache, the first stage of the
continuation), so a request pays only for the part of the solve that depends on it.

Parameters: ``hzd_planner.parameters`` (``planner_node --help`` lists them); ``robot_files`` adds robots
from robot description files (docs/robots.md), loaded here and in every solver process. ``max_queued_solves`` counts
the distinct solves running or waiting, goals and service requests together (one :class:`SolveBudget`); a
goal beyond it is rejected and a request answered "planner busy", both at once.

The same solve is also the ``plan_gait`` action (``hzd_interfaces/action/PlanGait``: feedback with the
queue position and IPOPT's progress, cancel that stops the solver process; ``hzd_planner.action_server``,
where a waiting goal holds no thread); the service stays for cache lookups and one-call clients.

A service request that waits for its solve holds an executor thread (an rclpy service answers from its
callback), so the executor has a thread for each of the most service solves ``max_queued_solves`` may
ever allow, one per running goal, and two more always free for cheap requests; the pool starts threads
only as they are needed. A request joins a running solve only when it asks for the same gait with the
same time limit.
"""

from __future__ import annotations

import concurrent.futures
import multiprocessing
import queue
import sys
import threading
import time

from hzd_ros.parameters import check_changes, declare_parameters
from hzd_ros.startup import run_node
from rcl_interfaces.msg import SetParametersResult
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.executors import MultiThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

from hzd_core.gait import Gait
from hzd_core.models.robot_files import load_robot_files
from hzd_interfaces.msg import Gait as GaitMsg
from hzd_interfaces.msg import PlanProgress
from hzd_interfaces.srv import PlanGait
from hzd_planner.action_server import PlanGaitActionServer, SolveBudget
from hzd_planner.cache import GaitCache
from hzd_planner.conversions import gait_to_msg
from hzd_planner.parameters import BY_NAME, MAX_QUEUED_SOLVES, PARAMETERS, usable_cache_dir
from hzd_planner.plan_requests import (
    PLANNER_BUSY,
    SERVICE_QOS,
    cache_key_of,
    checked_request,
    gait_request_fields,
)
from hzd_planner.robot_files import check_request_name
from hzd_planner.worker import prewarm, ready, solve_request

LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)


class PlannerNode(Node):
    def __init__(self):
        super().__init__("hzd_planner")
        self.parameters = declare_parameters(self, PARAMETERS)
        self.robot_files = self._load_robot_files(self.parameters["robot_files"])
        self._cache = GaitCache(usable_cache_dir(self.parameters["cache_dir"]))
        self._preload(self.parameters["preload_gaits"])
        self._budget = SolveBudget(self.parameters["max_queued_solves"])
        self.add_on_set_parameters_callback(self._on_set_parameters)

        context = multiprocessing.get_context("spawn")  # never fork a process that runs DDS threads
        self._progress_queue = context.Manager().Queue()
        self._pool = self._new_pool()
        self._pool_lock = threading.Lock()
        self._in_flight: dict[tuple, concurrent.futures.Future] = {}

        self._progress_pub = self.create_publisher(PlanProgress, "~/progress", 10)
        self._gait_pub = self.create_publisher(GaitMsg, "~/gait", LATCHED)
        self._service = self.create_service(
            PlanGait, "plan_gait", self._handle_plan_gait, callback_group=ReentrantCallbackGroup(),
            qos_profile=SERVICE_QOS,
        )
        # the same solve as a goal, with feedback and cancel (hzd_planner.action_server)
        self._action = PlanGaitActionServer(self, cache=self._cache, answer=self._answer, budget=self._budget,
                                            progress_queue=self._progress_queue,
                                            parallel=self.parameters["max_parallel_solves"],
                                            robot_files=self.robot_files)
        self._stop = threading.Event()
        self._progress_thread = threading.Thread(target=self._relay_progress, name="progress", daemon=True)
        self._progress_thread.start()
        self.get_logger().info(
            f"serving /plan_gait; cache {self._cache.cache_dir} ({len(self._cache)} gaits)"
        )

    @property
    def executor_threads(self) -> int:
        """Every service solve that may wait, every running goal, and two free for cheap requests."""
        return MAX_QUEUED_SOLVES + self.parameters["max_parallel_solves"] + 2

    def _on_set_parameters(self, parameters) -> SetParametersResult:
        """Runtime changes: only max_queued_solves (validated); it holds for the next goal or request."""
        changes, refused = check_changes(parameters, BY_NAME)
        if refused:
            return SetParametersResult(successful=False, reason=refused)
        if "max_queued_solves" in changes:
            self._budget.limit = changes["max_queued_solves"]
            self.parameters.update(changes)
            self.get_logger().info(f"max_queued_solves is now {self._budget.limit}")
        return SetParametersResult(successful=True)

    # ------------------------------------------------------------------ start-up
    def _load_robot_files(self, paths: list[str]) -> tuple[str, ...]:
        """Load and register each robot file here (requests are validated here) and return their paths for the
        solver processes, which register them too. A request names a robot in lowercase: so must the file."""
        loaded = load_robot_files(paths)
        for robot in loaded:
            check_request_name(robot)
            self.get_logger().info(f"robot {robot.robot.name} from robot file {robot.source.path} "
                                   f"(URDF {robot.source.urdf_path})")
        return tuple(str(robot.source.path) for robot in loaded)

    def _preload(self, paths: list[str]) -> None:
        for path in (p for p in paths if p):
            try:
                gait = Gait.load(path)
            except Exception as error:
                self.get_logger().error(f"cannot preload gait {path}: {error}")
                continue
            self._cache.preload(cache_key_of(gait_request_fields(gait)), gait)
            self.get_logger().info(f"preloaded gait {path} ({gait.robot}, w1={gait.weights.get('w1')}, "
                                   f"w2={gait.weights.get('w2')})")

    # ------------------------------------------------------------------ service
    def _handle_plan_gait(self, request: PlanGait.Request, response: PlanGait.Response) -> PlanGait.Response:
        started = time.monotonic()
        fields, refusal = checked_request(request)
        if refusal:
            response.success, response.message = False, refusal
            self.get_logger().warning(response.message)
            return response

        key = cache_key_of(fields)
        cached = self._cache.get(key, expect=fields)
        if cached is not None:
            return self._answer(response, cached, from_cache=True, note=f"from cache ({key})")

        future = self._join_or_submit(key, fields)
        if future is None:
            response.success = False
            response.message = f"{PLANNER_BUSY}: {self._budget.describe()}; try again when one has finished"
            self.get_logger().warning(response.message)
            return response
        answer = self._result_of(future)
        if not answer["success"]:
            response.success = False
            response.message = f"solve failed ({answer['status']}): {answer['message']}"
            self.get_logger().warning(response.message)
            return response
        try:
            gait = Gait.from_dict(answer["gait"])
        except ValueError as error:                   # the solver's own output failed validation
            response.success, response.message = False, f"solved gait refused: {error}"
            self.get_logger().error(response.message)
            return response
        note = f"solved in {time.monotonic() - started:.2f} s ({answer['status']})"
        if self._cache.put(key, gait) is None:
            note += f"; not cached ({self._cache.last_write_error})"
        return self._answer(response, gait, from_cache=False, note=note)

    def _join_or_submit(self, key: str, fields: dict) -> concurrent.futures.Future | None:
        """The running solve with the same gait and settings, a new one, or None when the queue is full."""
        flight = (key, fields.get("time_limit"))
        with self._pool_lock:
            future = self._in_flight.get(flight)
            if future is None:
                if not self._budget.take():
                    return None
                future = self._submit(key, fields)
                self._in_flight[flight] = future
                future.add_done_callback(lambda _: self._finished(flight))
            return future

    def _finished(self, flight: tuple) -> None:
        with self._pool_lock:
            self._in_flight.pop(flight, None)
        self._budget.give_back()

    def _result_of(self, future: concurrent.futures.Future) -> dict:
        try:
            return future.result()
        except Exception as error:  # noqa: BLE001 -- the worker died (native crash, killed)
            self._replace_broken_pool()
            return {"success": False, "status": "worker_died", "message": repr(error)}

    def _submit(self, key: str, fields: dict) -> concurrent.futures.Future:
        self._publish_progress(key, fields["robot"], "queued", 0, float("nan"), float("nan"), 0.0)
        return self._pool.submit(solve_request, fields, key, self._progress_queue)

    def _new_pool(self) -> concurrent.futures.ProcessPoolExecutor:
        """Solver workers that warm up when they start (worker.prewarm: the default AMBER NLP and the first
        stage of its continuation); one is started now, with a no-op job, so the first request finds it warm."""
        pool = concurrent.futures.ProcessPoolExecutor(
            max_workers=self.parameters["max_parallel_solves"],
            mp_context=multiprocessing.get_context("spawn"), initializer=prewarm, initargs=(self.robot_files,),
        )
        pool.submit(ready)
        return pool

    def _replace_broken_pool(self) -> None:
        with self._pool_lock:
            self._pool.shutdown(wait=False, cancel_futures=True)
            self._pool = self._new_pool()

    def _answer(self, response, gait: Gait, *, from_cache: bool, note: str) -> PlanGait.Response:
        message = gait_to_msg(gait, stamp=self.get_clock().now().to_msg())
        response.success = True
        response.from_cache = from_cache
        response.gait = message
        metrics = gait.metrics
        response.message = (
            f"{gait.robot} gait w1={gait.weights.get('w1')} w2={gait.weights.get('w2')}: "
            f"||S_e||_2={metrics.get('saltation_norm', float('nan')):.4g}, "
            f"torque cost={metrics.get('torque_cost', float('nan')):.4g}, "
            f"step {gait.step_duration:.3f} s; {note}"
        )
        self._gait_pub.publish(message)
        self.get_logger().info(response.message)
        return response

    # ------------------------------------------------------------------ progress
    def _relay_progress(self) -> None:
        while not self._stop.is_set():
            try:
                request_id, state, iteration, objective, inf_pr, elapsed = self._progress_queue.get(timeout=0.2)
            except queue.Empty:
                continue
            except (EOFError, OSError):  # manager gone at shutdown
                return
            self._publish_progress(request_id, "", state, iteration, objective, inf_pr, elapsed)
            self._action.feedback(request_id, state, iteration, objective, inf_pr)

    def _publish_progress(self, request_id, robot, state, iteration, objective, inf_pr, elapsed) -> None:
        message = PlanProgress()
        message.header.stamp = self.get_clock().now().to_msg()
        message.request_id = request_id
        message.robot = robot
        message.state = state
        message.iteration = iteration
        message.objective = objective
        message.constraint_violation = inf_pr
        message.elapsed = elapsed
        self._progress_pub.publish(message)

    def close(self) -> None:
        self._stop.set()
        self._action.close()
        self._stop_pool()

    def _stop_pool(self) -> None:
        """Stop the pool's workers now (a solve in flight included) and let its manager thread finish.

        ``shutdown(wait=False)`` alone leaves the manager thread closing its wake-up pipe while the
        interpreter exits: a race in Python 3.11's concurrent.futures that prints "Exception ignored ...
        Bad file descriptor" at about every other exit once a worker is alive (one is, from the start).
        """
        pool = self._pool
        workers = list((getattr(pool, "_processes", None) or {}).values())
        manager = getattr(pool, "_executor_manager_thread", None)
        pool.shutdown(wait=False, cancel_futures=True)
        for worker in workers:
            worker.kill()
        if manager is not None:
            manager.join(timeout=5.0)


SUMMARY = ("plans robust HZD gaits on request: the plan_gait action and service (hzd_interfaces), progress on "
           "~/progress, the last gait served latched on ~/gait")


def main(args=None) -> int:
    return run_node("planner_node", PlannerNode, summary=SUMMARY, specs=PARAMETERS, args=args,
                    make_executor=lambda node: MultiThreadedExecutor(num_threads=node.executor_threads),
                    stop=PlannerNode.close)


if __name__ == "__main__":
    sys.exit(main())
