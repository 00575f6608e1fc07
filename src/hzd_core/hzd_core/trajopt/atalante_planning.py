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

from hzd_core.trajopt import atalante_gait as nlp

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
    problems = []
    checks = (("speed", request.speed, nlp.SPEED_RANGE, "m/s"),
              ("step_duration", request.step_duration, nlp.STEP_TIME_RANGE, "s"),
              ("step_length", request.step_length, nlp.STEP_LENGTH_RANGE, "m"))
    for name, value, (low, high), unit in checks:
        if value is None:
            continue
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not low <= value <= high:
            problems.append(f"{name} = {value!r} is outside [{low:g}, {high:g}] {unit} (Atalante slow walking)")
    if None not in (request.speed, request.step_length, request.step_duration) and not problems:
        if abs(request.speed * request.step_duration - request.step_length) > 1e-6:
            problems.append("speed, step_length and step_duration disagree (speed x duration != length); "
                            "give at most two of them")
    try:
        subject_from_request(request.subject)
    except ValueError as error:
        problems.append(str(error))
    return problems


def solution_failures(problem, solution, metrics=None) -> list[str]:
    """Why a solve is not a gait (empty when it is): not converged, a constraint or an independent check off."""
    from hzd_core.planning import CHECK_TOLERANCE

    metrics = nlp.atalante_gait_metrics(problem, solution) if metrics is None else metrics
    failures = [] if solution.converged else [f"IPOPT did not converge: {solution.status}"]
    failures += [f"{name} violated by {value:.2e}" for name, value in solution.residuals.items()
                 if not value <= CHECK_TOLERANCE]
    checks = ["periodicity_error"] + (["saltation_consistency"] if metrics["saltation_consistency"] is not None
                                      else [])
    failures += [f"independent {name} check off by {metrics[name]:.2e}" for name in checks
                 if not metrics[name] <= CHECK_TOLERANCE]
    return failures


def plan_atalante(request, progress=None):
    """Solve the 3D NLP for a validated request; a PlanResult (gait only when every check passes).

    Without an ``initial_guess`` the solve starts from the nearest entry of the shipped gait library
    (:mod:`hzd_core.trajopt.atalante_library`); when none fits, the file is missing or damaged (logged), or
    that solve does not give a gait that passes the checks, it is solved cold (torque-only gait first).
    """
    from hzd_core.planning import CHECK_TOLERANCE, PlanResult
    from hzd_core.trajopt import atalante_library

    start = time.perf_counter()
    subject = subject_from_request(request.subject)
    num_intervals = ((request.num_nodes or nlp.DEFAULT_INTERVALS * 2 + 1) - 1) // 2
    problem = nlp.atalante_gait_problem(subject, num_intervals=num_intervals, with_saltation=request.w2 > 0)
    build_time = time.perf_counter() - start
    targets_given = dict(step_duration=request.step_duration, step_length=request.step_length, speed=request.speed)
    solve = dict(w1=request.w1, w2=request.w2, **targets_given, progress=progress)
    warm, source = None, "initial_guess"
    if request.initial_guess is not None:
        guess = guess_from_gait(problem, request.initial_guess)
        solution = problem.solve(guess=guess, time_limit=request.time_limit, **solve)
    else:
        duration, length, speed = problem.default_targets(**targets_given)
        warm, source = atalante_library.warm_start(
            problem, subject, request.w1, request.w2,
            {"step_duration": duration, "step_length": length, "speed": speed})
        solution = None
        if warm is not None:
            solution = problem.solve(guess=warm.guess, multipliers=warm.multipliers, time_limit=request.time_limit,
                                     **solve)
            failures = solution_failures(problem, solution)
            if failures:
                log.warning("Atalante gait from the %s did not pass (%s); solving it cold", source,
                            "; ".join(failures))
                source = f"torque-only gait (cold; the {source} failed: {failures[0]})"
                warm_wall = solution.wall_time
                solution = problem.solve(time_limit=max(request.time_limit - warm_wall, 1e-3), **solve)
                solution.wall_time += warm_wall
        else:
            source = f"torque-only gait (cold; {source})"
            solution = problem.solve(time_limit=request.time_limit, **solve)
    wall = time.perf_counter() - start
    metrics = nlp.atalante_gait_metrics(problem, solution)
    metrics.update(wall_time=wall, build_time=build_time, solve_time=solution.wall_time,
                   solver_status=solution.status, initial_point=source)
    failures = [f"{name} violated by {value:.2e}" for name, value in solution.residuals.items()
                if not value <= CHECK_TOLERANCE]
    checks = ["periodicity_error"] + (["saltation_consistency"] if metrics["saltation_consistency"] is not None
                                      else [])
    failures += [f"independent {name} check off by {metrics[name]:.2e}" for name in checks
                 if not metrics[name] <= CHECK_TOLERANCE]
    if not solution.converged:
        message = f"IPOPT did not converge: {solution.status} after {solution.iterations} iterations"
        return PlanResult(False, solution.status, message, None, solution.iterations, wall, metrics)
    if failures:
        message = "IPOPT converged but the gait fails its checks: " + "; ".join(failures)
        return PlanResult(False, "checks_failed", message, None, solution.iterations, wall, metrics)
    targets = {key: getattr(request, key) for key in ("speed", "step_length", "step_duration")
               if getattr(request, key) is not None}
    gait = nlp.solution_to_gait(problem, solution, weights={"w1": request.w1, "w2": request.w2},
                                metrics=metrics, targets=targets)
    message = (f"converged in {solution.iterations} iterations, {wall:.2f} s: ||S_e||_2 = "
               f"{metrics['saltation_norm']:.4g}, torque cost = {metrics['torque_cost']:.4g}")
    return PlanResult(True, solution.status, message, gait, solution.iterations, wall, metrics)


def guess_from_gait(problem, gait) -> np.ndarray:
    """Decision vector initialised from a previous Atalante gait with the same number of nodes."""
    K = problem.num_nodes
    trajectory = gait.trajectory
    if gait.robot != "atalante" or np.shape(trajectory["q"])[0] != K:
        raise ValueError(f"initial_guess must be an Atalante gait with {K} nodes")
    layout = problem.layout
    flat = np.zeros(layout.size)
    for name in ("q", "dq", "ddq", "u"):
        layout.set(flat, name, np.asarray(trajectory[name]).T)
    if "contact_force" in trajectory:
        layout.set(flat, "lambda", np.asarray(trajectory["contact_force"]).T)
    layout.set(flat, "T", gait.step_duration)
    layout.set(flat, "alpha", gait.alpha)
    problem.fill_lifted(flat)
    return flat
