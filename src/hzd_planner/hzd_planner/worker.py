"""Gait solves in worker processes, so a long solve never blocks the planner node.

IPOPT holds the GIL for the whole solve, and a crash in native code must not take the node
down: each solve runs in a process of a spawn-context pool. Progress flows back through a
multiprocessing queue. Nothing here imports rclpy.

A solver process is started ahead of its request and warmed (:func:`prewarm`: imports, the default
AMBER NLP, the first stage of its continuation), so that a request pays only for its own solve.
"""

from __future__ import annotations

import os
import signal
import sys
import time
import traceback

WARM_UP_NICE = 10


def prewarm(robot_files=()) -> None:
    """Ready this process for requests (see :func:`hzd_core.planning.warm_up`); never raises. ``robot_files``:
    the robots the node loaded from robot description files, registered here too (their requests name them).

    The initializer of the pool's workers and the first thing a spare solver process does. A failure
    here only costs the first request its speed (it builds what it needs itself), or, for a robot file
    that no longer loads (edited since the node loaded it), its robot's requests (answered as for an
    unknown robot), so it is reported on stderr and otherwise ignored: an initializer that raised would
    break the whole pool.
    """
    # Ctrl-C on the node's terminal reaches every process of its group: the node stops its solver processes
    # itself (and they end when it is gone), so they ignore it instead of printing a KeyboardInterrupt each.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    started = time.monotonic()
    # A spare warms up right after a solve ends, i.e. while a demo or a lab starts to walk with the gait
    # just planned: it must not take CPU from the simulator or the robot's software, so it warms up at
    # a low priority and goes back to the normal one for its own solve (where the system allows it).
    priority = os.getpriority(os.PRIO_PROCESS, 0)
    os.setpriority(os.PRIO_PROCESS, 0, min(priority + WARM_UP_NICE, 19))
    try:
        from hzd_core.models.robot_files import load_robot_files
        from hzd_core.planning import warm_up
        from hzd_core.robots import DEFAULT_ROBOT

        load_robot_files(robot_files)
        status = warm_up(DEFAULT_ROBOT)
        print(f"hzd planner worker {os.getpid()}: warmed up in {time.monotonic() - started:.2f} s ({status})",
              file=sys.stderr, flush=True)
    except Exception:  # noqa: BLE001 -- see above
        print(f"hzd planner worker: warm-up failed (requests will build what they need):\n{traceback.format_exc()}",
              file=sys.stderr, flush=True)
    finally:
        try:
            os.setpriority(os.PRIO_PROCESS, 0, priority)
        except OSError:      # no CAP_SYS_NICE: solves run at the lower priority (same speed on an idle machine)
            pass


def ready() -> bool:
    """A no-op job: submitted at start so that the pool starts (and warms) a worker before the first request."""
    return True


def serve_one(jobs, answers, progress_queue, robot_files=()) -> None:
    """Body of a spare solver process: warm up, wait for one ``(fields, request_id)`` job, send its answer."""
    prewarm(robot_files)
    try:
        fields, request_id = jobs.recv()
    except (EOFError, OSError):          # the node went away (or never needed this process)
        return
    answers.send(solve_request(fields, request_id, progress_queue))
    answers.close()


def solve_request(fields: dict, request_id: str, progress_queue) -> dict:
    """Solve one plan request in a worker process; returns a plain dict (picklable).

    ``fields`` are a checked request's (:func:`hzd_planner.plan_requests.checked_request`): PlanRequest keyword
    arguments, the request's ``robot_file`` (loaded here first: the node loaded it too, but this process may have
    started before) and its robot's model hash (planned on that model only). The answer holds ``success``, ``status``,
    ``message`` and, on success, ``gait`` (the gait file's dict).
    """
    from hzd_core.planning import PlanRequest, plan_gait
    from hzd_planner.robot_files import check_model_unchanged, load_requested, plan_request_arguments

    started = time.monotonic()

    def progress(iteration, objective, inf_pr, elapsed):
        progress_queue.put((request_id, "solving", int(iteration), float(objective), float(inf_pr), float(elapsed)))

    try:
        if fields.get("robot_file"):
            load_requested(fields["robot_file"])
        check_model_unchanged(fields)
        request = PlanRequest(**plan_request_arguments(fields))
        request.validate()
        progress_queue.put((request_id, "solving", 0, float("nan"), float("nan"), 0.0))
        result = plan_gait(request, progress=progress)
    except ValueError as error:
        return {"success": False, "status": "invalid_request", "message": str(error)}
    except Exception as error:  # report, never crash the pool
        return {
            "success": False,
            "status": "error",
            "message": f"planner error: {error!r}\n{traceback.format_exc(limit=5)}",
        }
    elapsed = time.monotonic() - started
    state = "succeeded" if result.success else "failed"
    progress_queue.put((request_id, state, int(result.iterations or 0), float("nan"), float("nan"), elapsed))
    answer = {"success": bool(result.success), "status": str(result.status), "message": str(result.message)}
    if result.success and result.gait is not None:
        answer["gait"] = result.gait.to_dict()
    return answer
