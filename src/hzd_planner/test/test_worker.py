"""Solver processes: a spare process warms up before its job, then answers it starting from the kept first stage."""

from __future__ import annotations

import multiprocessing
import queue

from hzd_core.trajopt.solve import CONVERGED_STATUSES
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
