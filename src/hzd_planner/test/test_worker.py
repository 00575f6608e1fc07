"""Solver processes: a spare process warms up before its job, then answers it starting from the kept first stage."""

from __future__ import annotations

import concurrent.futures
import multiprocessing
import queue

from walker_robot import NAME, robot_file_data, write_robot

from hzd_core import robots
from hzd_core.trajopt.solve import CONVERGED_STATUSES
from hzd_interfaces.srv import PlanGait
from hzd_planner.plan_requests import checked_request
from hzd_planner.worker import serve_one, solve_request


def test_a_spare_solver_process_warms_up_then_answers_its_one_job(tmp_path, monkeypatch):
    monkeypatch.setenv("HZD_NLP_CACHE_DIR", str(tmp_path / "nlp"))        # inherited by the spawned process
    # without the gait library a request goes the continuation's way, whose first stage the warm-up solves
    monkeypatch.setenv("HZD_AMBER_LIBRARY", "off")
    context = multiprocessing.get_context("spawn")
    jobs_out, jobs_in = context.Pipe(duplex=False)
    answers_out, answers_in = context.Pipe(duplex=False)
    progress = context.Queue()
    process = context.Process(target=serve_one, args=(jobs_out, answers_in, progress), daemon=True)
    process.start()
    try:
        jobs_in.send(({"robot": "amber3m", "w1": 1.0, "w2": 1.0, "time_limit": 60.0}, "request-1"))
        assert answers_out.poll(180), "no answer from the solver process"
        answer = answers_out.recv()
        process.join(30)
        assert process.exitcode == 0, "one job, then the process ends"
    finally:
        if process.is_alive():
            process.kill()
    assert answer["success"], answer["message"]
    first, second = answer["gait"]["metrics"]["stages"]
    assert first["reused"], "the warm-up solved the torque-only stage before the job came"
    assert second["weights"] == [1.0, 1.0] and second["status"] in CONVERGED_STATUSES
    assert list((tmp_path / "nlp").glob("*.casadi")), "the warm-up stored the NLP in the cache"
    states = []
    while True:
        try:
            states.append(progress.get(timeout=1.0)[1])
        except queue.Empty:
            break
    assert "solving" in states and states[-1] == "succeeded"


def test_an_invalid_request_is_answered_not_raised():
    answer = solve_request({"robot": "amber3m", "w1": -1.0, "w2": 1.0}, "bad", queue.SimpleQueue())
    assert not answer["success"] and answer["status"] == "invalid_request" and "w1" in answer["message"]


def test_a_robot_file_edited_after_the_node_checked_the_request_is_not_solved(tmp_path, monkeypatch):
    """The node checks a request (and keys the cache) on the robot file as it read it; a solver process started
    since reads the file again: edited meanwhile, the request is refused there, not solved on another model."""
    monkeypatch.setenv("HZD_CACHE_DIR", str(tmp_path / "cache"))          # inherited by the spawned process
    robot_file = write_robot(tmp_path / "robot")
    request = PlanGait.Request(robot_file=str(robot_file), w1=1.0, w2=1.0, time_limit=1e-9)
    try:
        fields, refusal = checked_request(request)
    finally:
        robots.unregister(NAME)
    assert not refusal, refusal
    stiffer = robot_file_data()
    stiffer["transmission"]["gear_ratio"] = 40.0              # another model: another armature
    write_robot(tmp_path / "robot", stiffer)
    context = multiprocessing.get_context("spawn")
    with context.Manager() as manager, concurrent.futures.ProcessPoolExecutor(1, mp_context=context) as pool:
        answer = pool.submit(solve_request, fields, "edited", manager.Queue()).result(timeout=300)
    assert answer["status"] == "invalid_request" and "changed since the planner checked" in answer["message"], answer
