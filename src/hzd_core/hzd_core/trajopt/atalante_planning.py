"""``plan_gait`` for the exoskeleton: request checks and the solve -> checked Gait path (see hzd_core.planning).

    PlanRequest(robot="atalante", w1=1e-6, w2=1e6, subject={"height": 1.75, "mass": 70.0})

``subject`` is the wearer: ``height`` (m) and ``mass`` (kg), optionally ``thigh_length`` and
``shank_length`` (m; default Winter's proportions of the height); None is the empty exoskeleton.
The same success rule as AMBER's: IPOPT converged AND every constraint/bound and the independent
periodicity (and, when the surrogate is in the NLP, saltation-consistency) checks pass.
"""

from __future__ import annotations

import logging
import time

import numpy as np

from hzd_core.plan_result import PlanResult, checked_result, guess_from_nodes, request_targets
from hzd_core.trajopt import atalante_library
from hzd_core.trajopt import flat_foot_gait as nlp
from hzd_core.trajopt.planner_steps import solve_request

DEFAULT_NUM_NODES = 2 * nlp.DEFAULT_INTERVALS + 1
SUBJECT_KEYS = ("height", "mass", "thigh_length", "shank_length")

log = logging.getLogger(__name__)


def subject_from_request(subject: dict | None):
    """The HumanSubject of a request's ``subject`` dict (ValueError naming what is wrong), checked against
    the exoskeleton's adjustment range."""
    from hzd_core.human import HumanSubject
    from hzd_core.models.atalante import build_model

    human = HumanSubject.from_mapping(subject)
    if human is not None:
        build_model(human)      # the exoskeleton's adjustment range refuses out-of-range segment lengths
    return human


def request_problems(request) -> list[str]:
    """What is wrong with an Atalante request (targets within the slow-walking ranges, subject)."""
    problems = target_problems(request, nlp.EXOSKELETON_BOUNDS, "Atalante slow walking")
    try:
        subject_from_request(request.subject)
    except ValueError as error:
        problems.append(str(error))
    return problems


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


def plan_atalante(request, progress=None) -> PlanResult:
    """Solve the 3D NLP for a validated request; a PlanResult (gait only when every check passes).

    Without an ``initial_guess`` the solve starts from the nearest entry of the shipped gait library
    (:mod:`hzd_core.trajopt.atalante_library`); when none fits, the file is missing or damaged (logged), or
    that solve does not give a gait that passes the checks, it is solved cold (torque-only gait first).
    """
    start = time.perf_counter()
    subject = subject_from_request(request.subject)
    num_intervals = ((request.num_nodes or DEFAULT_NUM_NODES) - 1) // 2
    problem = nlp.atalante_gait_problem(subject, num_intervals=num_intervals, with_saltation=request.w2 > 0)
    return plan_on(problem, request, progress, start, lambda solve: solve_from_library(
        problem, request.time_limit, solve,
        lambda w1, w2, targets: atalante_library.warm_start(problem, subject, w1, w2, targets)))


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


def solve_from_library(problem, time_limit: float, solve: dict, find_start, robot_label: str = "Atalante"):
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


plan = plan_atalante        # the registry's name (hzd_core.planning.PLANNERS)


def warm_up(robot: str = "atalante") -> str:
    """Nothing: the exoskeleton's NLP depends on the wearer, which only a request names."""
    return "nothing to warm up"


def guess_from_gait(problem, gait) -> np.ndarray:
    """Decision vector initialised from a previous gait of the same robot with the same number of nodes."""
    if gait.robot != problem.model.name:
        raise ValueError(f"initial_guess must be a gait of {problem.model.name!r} with {problem.num_nodes} nodes")
    flat = guess_from_nodes(problem, gait)
    problem.fill_lifted(flat)
    return flat
