"""The planner node: serves robust HZD gaits over the ``plan_gait`` service.

Thin over hzd_core.planning. Every request is validated and answered (a bad request gets
success=False and a message that says what to fix); solves run in worker processes so the
node keeps answering (cache hits, bad requests, other solves) while IPOPT works; solved gaits
are cached on disk by request content; progress is published on ``~/progress``; the last gait
served is latched on ``~/gait``. The worker processes start with the node and warm up before the
first request (hzd_planner.worker.prewarm: the AMBER NLP from its disk cache, the first stage of the
continuation), so a request pays only for the part of the solve that depends on it.

Parameters:
  cache_dir (str)            where solved gaits are kept (default $HZD_CACHE_DIR/gaits or ~/.cache/hzd/gaits)
  preload_gaits (str[])      gait files served for the requests they answer, loaded at start
  max_parallel_solves (int)  worker processes (default 1: the solves share 2 cores)
  max_queued_solves (int)    distinct solves running or waiting at once (default 4); a request beyond
                             that is answered at once with "busy", never dropped

The same solve is also the ``plan_gait`` action (``hzd_interfaces/action/PlanGait``: feedback with the
queue position and IPOPT's progress, cancel that stops the solver process; ``hzd_planner.action_server``);
the service stays for cache lookups and one-call clients.

The executor has ``2 max_queued_solves + 2`` threads: at most ``max_queued_solves`` service solves and
as many action goals wait, so validation, cache hits and "busy" answers never queue behind solves. A
request joins a running solve only when it asks for the same gait with the same time limit.
"""

from __future__ import annotations

import concurrent.futures
import multiprocessing
import queue
import threading
import time

import rclpy
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.executors import ExternalShutdownException, MultiThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

from hzd_core.gait import Gait
from hzd_interfaces.msg import Gait as GaitMsg
from hzd_interfaces.msg import PlanProgress
from hzd_interfaces.srv import PlanGait
from hzd_planner.action_server import PlanGaitActionServer
from hzd_planner.cache import GaitCache, default_cache_dir, request_key
from hzd_planner.conversions import gait_to_msg
from hzd_planner.worker import prewarm, ready, solve_request

# Reliable like the default service QoS, but a deep queue: a burst of requests is taken and answered
# ("busy" beyond max_queued_solves), not dropped by a keep-last-10 history.
SERVICE_QOS = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)


def request_fields(request: PlanGait.Request) -> dict:
    """PlanRequest keyword arguments from a service request (0 means 'free' for targets)."""

    def optional(value: float):
        return None if value == 0.0 else float(value)

    subject_values = (
        request.subject_height,
        request.subject_mass,
        request.subject_thigh_length,
        request.subject_shank_length,
    )
    subject = None
    if any(value != 0.0 for value in subject_values):
        subject = {
            "height": request.subject_height,
            "mass": request.subject_mass,
            "thigh_length": optional(request.subject_thigh_length),
            "shank_length": optional(request.subject_shank_length),
        }
    return {
        "robot": request.robot.strip().lower(),
        "w1": float(request.w1),
        "w2": float(request.w2),
        "speed": optional(request.speed),
        "step_length": optional(request.step_length),
        "step_duration": optional(request.step_duration),
        "num_nodes": int(request.num_nodes) or None,
        "time_limit": float(request.time_limit),
        "subject": subject,
    }


def gait_request_fields(gait: Gait) -> dict:
    """The request a ready-made gait file answers (for preloading)."""
    targets = gait.targets or {}
    return {
        "robot": gait.robot,
        "w1": float(gait.weights.get("w1", 0.0)),
        "w2": float(gait.weights.get("w2", 0.0)),
        "speed": targets.get("speed"),
        "step_length": targets.get("step_length"),
        "step_duration": targets.get("step_duration"),
        "num_nodes": targets.get("num_nodes") or gait.metrics.get("num_nodes") or len(gait.trajectory.get("t", [])),
        "subject": targets.get("subject"),
    }


def cache_key_of(fields: dict) -> str:
    return request_key(normalised_request(fields))


def normalised_request(fields: dict) -> dict:
    """What determines the gait, in one form for service requests and preloaded gait files alike: no time
    limit (a gait solved with more time is the same gait), the default node count filled in, and a
    wearer's segment lengths filled in from the height as the planner does (Winter's proportions)."""
    from hzd_core.human import HumanSubject
    from hzd_core.planning import default_num_nodes

    normal = {key: value for key, value in fields.items() if key != "time_limit"}
    normal["num_nodes"] = int(normal.get("num_nodes") or default_num_nodes(normal.get("robot", "")))
    subject = normal.get("subject")
    if isinstance(subject, dict):
        try:
            human = HumanSubject.from_mapping(subject)
        except ValueError:
            return normal                       # invalid: validation refuses the request anyway
        normal["subject"] = human.as_mapping()
    return normal


class PlannerNode(Node):
    def __init__(self):
        super().__init__("hzd_planner")
        self.declare_parameter("cache_dir", str(default_cache_dir()))
        self.declare_parameter("preload_gaits", [""])
        self.declare_parameter("max_parallel_solves", 1)
        self.declare_parameter("max_queued_solves", 4)

        self._cache = GaitCache(self.get_parameter("cache_dir").value)
        self._preload(self.get_parameter("preload_gaits").value)

        context = multiprocessing.get_context("spawn")  # never fork a process that runs DDS threads
        self._progress_queue = context.Manager().Queue()
        self._pool = self._new_pool()
        self._pool_lock = threading.Lock()
        self._in_flight: dict[tuple, concurrent.futures.Future] = {}
        self.max_queued_solves = max(1, int(self.get_parameter("max_queued_solves").value))

        self._progress_pub = self.create_publisher(PlanProgress, "~/progress", 10)
        self._gait_pub = self.create_publisher(GaitMsg, "~/gait", LATCHED)
        self._service = self.create_service(
            PlanGait, "plan_gait", self._handle_plan_gait, callback_group=ReentrantCallbackGroup(),
            qos_profile=SERVICE_QOS,
        )
        # the same solve as a goal, with feedback and cancel (hzd_planner.action_server)
        self._action = PlanGaitActionServer(self, parallel=int(self.get_parameter("max_parallel_solves").value),
                                            queued=self.max_queued_solves)
        self._stop = threading.Event()
        self._progress_thread = threading.Thread(target=self._relay_progress, name="progress", daemon=True)
        self._progress_thread.start()
        self.get_logger().info(
            f"serving /plan_gait; cache {self._cache.cache_dir} ({len(self._cache)} gaits)"
        )

    # ------------------------------------------------------------------ start-up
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
        fields = request_fields(request)
        try:
            self._validate(fields)
        except ValueError as error:
            response.success = False
            response.message = f"invalid request: {error}"
            self.get_logger().warning(response.message)
            return response

        key = cache_key_of(fields)
        cached = self._cache.get(key, expect=fields)
        if cached is not None:
            return self._answer(response, cached, from_cache=True, note=f"from cache ({key})")

        future = self._join_or_submit(key, fields)
        if future is None:
            response.success = False
            response.message = (f"planner busy: {len(self._in_flight)} solves running or queued (max_queued_solves "
                                f"{self.max_queued_solves}); try again when one has finished")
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

    @staticmethod
    def _validate(fields: dict) -> None:
        from hzd_core.planning import PlanRequest

        PlanRequest(**fields).validate()

    def _join_or_submit(self, key: str, fields: dict) -> concurrent.futures.Future | None:
        """The running solve with the same gait and settings, a new one, or None when the queue is full."""
        flight = (key, fields.get("time_limit"))
        with self._pool_lock:
            future = self._in_flight.get(flight)
            if future is None:
                if len(self._in_flight) >= self.max_queued_solves:
                    return None
                future = self._submit(key, fields)
                self._in_flight[flight] = future
                future.add_done_callback(lambda _: self._finished(flight))
            return future

    def _finished(self, flight: tuple) -> None:
        with self._pool_lock:
            self._in_flight.pop(flight, None)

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
            max_workers=max(1, int(self.get_parameter("max_parallel_solves").value)),
            mp_context=multiprocessing.get_context("spawn"), initializer=prewarm,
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


def main(args=None) -> None:
    rclpy.init(args=args)
    node = None
    try:
        node = PlannerNode()
        # threads: every service solve and action goal that may wait, plus two always free for cheap requests
        executor = MultiThreadedExecutor(num_threads=2 * node.max_queued_solves + 2)
        executor.add_node(node)
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.close()
            node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    main()
