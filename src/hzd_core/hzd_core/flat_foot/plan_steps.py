"""The steps of every flat-foot biped's planner (the exoskeleton's, a robot file's): a request's targets against
the NLP's bounds, the solve from a gait library's nearest entry or cold, and the checked result."""

from __future__ import annotations

import logging

import numpy as np

from hzd_core.flat_foot import gait as nlp
from hzd_core.plan_result import PlanResult, checked_result, guess_from_nodes, request_targets
from hzd_core.trajopt.planner_steps import solve_request

log = logging.getLogger(__name__)


def target_problems(request, bounds: dict, label: str) -> list[str]:
    """The request's speed, step duration and step length outside ``bounds`` (the NLP's, by name), or
    disagreeing with each other."""
    problems = []
    checks = (("speed", request.speed, bounds["speed"], "m/s"),
              ("step_duration", request.step_duration, bounds["step_time"], "s"),
              ("step_length", request.step_length, bounds["step_length"], "m"))
    for name, value, (low, high), unit in checks:
        if value is None:
            continue
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not low <= value <= high:
            problems.append(f"{name} = {value!r} is outside [{low:g}, {high:g}] {unit} ({label})")
    if None not in (request.speed, request.step_length, request.step_duration) and not problems:
        if abs(request.speed * request.step_duration - request.step_length) > 1e-6:
            problems.append("speed, step_length and step_duration disagree (speed x duration != length); "
                            "give at most two of them")
    return problems


def plan_on(problem, request, progress, start: float, solve_without_guess, metrics_extra=None) -> PlanResult:
    """The request solved on ``problem`` (from its ``initial_guess``, else ``solve_without_guess(solve
    arguments) -> (solution, where it started)``), measured and checked: a PlanResult."""
    solution, source, times = solve_request(problem, request, progress, start, guess_from_gait, solve_without_guess)
    metrics = nlp.flat_foot_gait_metrics(problem, solution)
    metrics.update(**times, solver_status=solution.status, initial_point=source, **(metrics_extra or {}))
    targets = request_targets(request)
    return checked_result(solution, metrics, nlp.independent_checks(metrics), lambda: nlp.solution_to_gait(
        problem, solution, weights={"w1": request.w1, "w2": request.w2}, metrics=metrics, targets=targets),
        times["wall_time"])


def solve_from_library(problem, time_limit: float, solve: dict, find_start, robot_label: str):
    """(solution, where it started): from ``find_start(w1, w2, targets) -> (WarmStart or None, where or why
    not)``, a library's nearest entry, else (none fits, or that solve fails a check) cold from the torque-only
    gait."""
    targets = dict(zip(("step_duration", "step_length", "speed"), problem.default_targets(
        step_duration=solve["step_duration"], step_length=solve["step_length"], speed=solve["speed"]), strict=True))
    warm, source = find_start(solve["w1"], solve["w2"], targets)
    if warm is None:
        return problem.solve(time_limit=time_limit, **solve), f"torque-only gait (cold; {source})"
    solution = problem.solve(guess=warm.guess, multipliers=warm.multipliers, from_neighbour=True,
                             time_limit=time_limit, **solve)
    failures = nlp.solution_failures(problem, solution)
    if not failures:
        return solution, source
    log.warning("%s gait from the %s did not pass (%s); solving it cold", robot_label, source, "; ".join(failures))
    warm_wall = solution.wall_time
    solution = problem.solve(time_limit=max(time_limit - warm_wall, 1e-3), **solve)
    solution.wall_time += warm_wall
    return solution, f"torque-only gait (cold; the {source} failed: {failures[0]})"


def guess_from_gait(problem, gait) -> np.ndarray:
    """Decision vector initialised from a previous gait of the same robot with the same number of nodes."""
    if gait.robot != problem.model.name:
        raise ValueError(f"initial_guess must be a gait of {problem.model.name!r} with {problem.num_nodes} nodes")
    flat = guess_from_nodes(problem, gait)
    problem.fill_lifted(flat)
    return flat
