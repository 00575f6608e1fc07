"""The planar point-foot biped planner behind :func:`hzd_core.planning.plan_gait`: request checks, the solve, the
checks, the metrics and the gait file (the registry entries ``amber3m`` and ``rabbit`` of
:mod:`hzd_core.planning`). Every robot-dependent number comes from the robot's parameter file, found by the
request's robot name (:data:`hzd_core.models.MODEL_FILES`)."""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field

import numpy as np

from hzd_core import robots
from hzd_core.gait import Gait
from hzd_core.plan_result import (
    PlanResult,
    checked_result,
    guess_from_nodes,
    is_number,
    request_targets,
)
from hzd_core.planar.metrics import INDEPENDENT_CHECKS, gait_metrics, model_num_nodes
from hzd_core.robots import DEFAULT_ROBOT
from hzd_core.trajopt.planner_steps import orbit_gait, solve_request

MAX_STEP_LENGTH = 0.8          # m: the leg's reach

log = logging.getLogger(__name__)


def request_problems(request) -> list[str]:
    """What is wrong with a planar-biped request: targets within the model file's bounds, no wearer."""
    from hzd_core.planar.model import planar_model

    bounds = planar_model(request.robot).bounds
    v_low, v_high = bounds["hip_forward_velocity"]
    t_low, t_high = bounds["step_time"]
    problems = []
    checks = (("speed", request.speed, v_low, v_high, "m/s (the lab's hip forward velocity bounds)"),
              ("step_duration", request.step_duration, t_low, t_high, "s (the lab's step time bounds)"),
              ("step_length", request.step_length, v_low * t_low, min(v_high * t_high, MAX_STEP_LENGTH),
               "m (speed bounds x step time bounds, and the leg's reach)"))
    for name, value, low, high, unit in checks:
        if value is not None and (not is_number(value) or not low <= value <= high):
            problems.append(f"{name} = {value!r} is outside [{low:g}, {high:g}] {unit}")
    problems += _consistency_problems(request, v_low, v_high)
    if request.subject is not None:
        problems.append(f"subject is for the exoskeleton; {request.robot} takes no subject")
    return problems


def _consistency_problems(request, v_low, v_high) -> list[str]:
    """Speed, step length and duration agree, and what two of them imply is within the bounds."""
    speed, length, duration = request.speed, request.step_length, request.step_duration
    if all(is_number(v) for v in (speed, length, duration)):
        if abs(speed * duration - length) > 1e-6:
            return ["speed, step_length and step_duration disagree (speed x duration != length); "
                    "give at most two of them"]
    elif is_number(length) and is_number(duration):
        if not v_low <= length / duration <= v_high:
            return [f"step_length / step_duration = {length / duration:.3g} m/s is outside [{v_low:g}, {v_high:g}]"]
    elif is_number(speed) and is_number(duration) and speed * duration > MAX_STEP_LENGTH:
        return [f"speed x step_duration exceeds the {MAX_STEP_LENGTH} m step the leg can reach"]
    return []


def plan(request, progress=None) -> PlanResult:
    """Solve the planar gait NLP for a validated request; a PlanResult (a gait only when every check passes).

    Without an ``initial_guess`` the solve starts from the shipped gait library's entries on either side of
    the request's weighting (:mod:`hzd_core.planar.library`); where none fits, or no start gives a
    gait that passes the checks, by the continuation from the torque-only gait.
    """
    from hzd_core.planar.gait import gait_problem
    from hzd_core.planar.model import planar_model

    start = time.perf_counter()
    model = planar_model(request.robot)
    problem = gait_problem(model, num_intervals=((request.num_nodes or model_num_nodes(model)) - 1) // 2)
    solution, source, times = solve_request(problem, request, progress, start, guess_from_gait,
                                            lambda solve: solve_from_library(problem, request.time_limit, solve))
    metrics = gait_metrics(problem, solution)
    metrics.update(**times, initial_point=source)
    metrics.update(_robot_file(problem.model.params))
    return checked_result(solution, metrics, INDEPENDENT_CHECKS,
                          lambda: solution_to_gait(problem, solution, request, metrics), times["wall_time"])


def _robot_file(params: dict) -> dict:
    """The robot file and URDF a model derived from them was planned on, by content (hzd_core.planar.robot_file);
    nothing for a packaged parameter file."""
    source = params.get("robot_file")
    return {"robot_file": {key: source[key] for key in ("file", "sha256", "urdf", "urdf_sha256")}} if source else {}


def solve_from_library(problem, time_limit: float, solve: dict):
    """(solution, where it started): the best checked gait from the library's starts
    (:func:`hzd_core.planar.library.starts`), else the continuation from the torque-only gait."""
    from hzd_core.planar import library as planar_library

    targets = {key: solve[key] for key in ("step_duration", "step_length", "speed")}
    starts, source = planar_library.starts(problem, solve["w1"], solve["w2"], targets)
    runs = _solve_from_starts(problem, starts, time_limit, solve)
    if runs.best is not None:
        return runs.totalled(runs.best), source if len(starts) == 1 else f"{source}; kept the gait from {runs.kept}"
    if runs.timed_out:            # the time is spent: the last start's unconverged gait, reported as such
        return runs.totalled(runs.last), f"{source} (time limit reached)"
    if starts:
        log.warning("no gait from the %s converged and passed its checks; solving by the continuation", source)
        source = f"the {source} gave no gait that passes the checks"
    solution = problem.solve(**{**solve, "progress": runs.shifted(solve["progress"])},
                             time_limit=max(time_limit - runs.wall_time, 1e-3))
    return runs.totalled(solution), f"torque-only gait (continuation; {source})"


def _solve_from_starts(problem, starts, time_limit: float, solve: dict) -> _Runs:
    """Solve from each start while there is time; keep the converged, checked gait of least objective."""
    from hzd_core.plan_result import check_failures

    runs = _Runs([float(solve["w1"]), float(solve["w2"])])
    for start in starts:
        if runs.wall_time >= time_limit or runs.timed_out:
            break
        solution = problem.solve(**{**solve, "progress": runs.shifted(solve["progress"])}, guess=start.guess,
                                 multipliers=start.multipliers, kappa=start.kappa,
                                 time_limit=time_limit - runs.wall_time)
        runs.add(solution, start.label(), check_failures(solution, gait_metrics(problem, solution), INDEPENDENT_CHECKS))
    return runs


@dataclass
class _Runs:
    """The IPOPT runs of one request from the library's starts: the best that passed, the totals, the stages."""

    weights: list
    best: object = None
    kept: str = ""
    last: object = None
    timed_out: bool = False
    wall_time: float = 0.0
    iterations: int = 0
    reports: int = 0              # progress reports so far: a run reports its iterations 0..n
    stages: list = field(default_factory=list)

    def shifted(self, progress):
        """``progress`` continued after the runs so far (iteration numbers and elapsed time), or None."""
        if progress is None:
            return None
        offset, elapsed = self.reports, self.wall_time
        return lambda i, f, inf, t: progress(i + offset, f, inf, t + elapsed)

    def add(self, solution, label: str, failures: list[str]) -> None:
        self.wall_time += solution.wall_time
        self.iterations += solution.iterations
        self.reports += solution.iterations + 1
        self.last, self.timed_out = solution, solution.status == "Maximum_WallTime_Exceeded"
        self.stages.append({"weights": list(self.weights), "start": label, "status": solution.status,
                            "checks": failures, "iterations": solution.iterations, "wall_time": solution.wall_time,
                            "objective": float(solution.objective)})
        if solution.converged and not failures and (self.best is None or solution.objective < self.best.objective):
            self.best, self.kept = solution, label

    def totalled(self, solution):
        """``solution`` (one of these runs, or a later solve) with the iterations, time and stages of them all."""
        if any(solution is stage_solution for stage_solution in (self.best, self.last)):
            solution.wall_time, solution.iterations, solution.stages = self.wall_time, self.iterations, self.stages
        else:
            solution.wall_time += self.wall_time
            solution.iterations += self.iterations
            solution.stages = self.stages + solution.stages
        return solution


def default_num_nodes(robot: str) -> int:
    """Collocation nodes of a request for ``robot`` that names none (its parameter file's ``num_nodes``)."""
    from hzd_core.planar.model import planar_model

    return model_num_nodes(planar_model(robot))


def warm_up(robot: str = DEFAULT_ROBOT) -> str:
    """Load (or build) the default NLP, read the gait library, and solve the first continuation stage (the
    torque-only gait from the reference guess, which requests with step targets start from)."""
    from hzd_core.planar import library as planar_library
    from hzd_core.planar.gait import gait_problem
    from hzd_core.planar.model import planar_model
    from hzd_core.trajopt.gait_library import LibraryError

    problem = gait_problem(planar_model(robot), num_intervals=(default_num_nodes(robot) - 1) // 2)
    status = problem.warm_up()
    try:
        library = f"gait library of {len(planar_library.load_library(robot).entries)} gaits"
    except LibraryError as error:
        library = f"no gait library ({error})"
    return f"{robots.robot(robot).label} NLP cache {problem.cache_status}, {library}, torque-only stage {status}"


def solution_to_gait(problem, solution, request, metrics) -> Gait:
    """The solved orbit as a Gait, its phase the linearised hip position between the solution's bounds."""
    model = problem.model
    phase = {"type": "state_linear", "variable": "linearised hip position relative to the stance foot",
             "coefficients": model.phase_coefficients.tolist(), "range": list(solution.theta_range)}
    return orbit_gait(model, solution, contact=model.contact, weights={"w1": request.w1, "w2": request.w2},
                      phase=phase, metrics=metrics, targets=request_targets(request))


def guess_from_gait(problem, gait: Gait) -> np.ndarray:
    """Decision vector of ``problem`` initialised from a previous gait's nodes."""
    flat = guess_from_nodes(problem, gait)
    problem.layout.set(flat, "theta", gait.phase["range"])
    return flat
