"""Gait planning API: request -> HZD gait NLP -> checked, self-describing Gait.

    from hzd_core.planning import PlanRequest, PlanResult, plan_gait, SUPPORTED_ROBOTS
    request = PlanRequest(robot="amber3m", w1=1.0, w2=1.0)
    request.validate()                       # ValueError that says what to fix
    result = plan_gait(request, progress=print_progress)
    if result.success:
        result.gait.save("gait.yaml")

``result.success`` is True only when IPOPT converged AND the independent checks pass
(periodicity through the reset map, collocation defects, guard, every bound). A failed or
unconverged solve is ``success=False`` with ``gait=None``: a half-solved gait is never returned.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from hzd_core.gait import Gait

SUPPORTED_ROBOTS = ("amber3m", "atalante")
CHECK_TOLERANCE = 1e-6          # feasibility of every constraint / bound of the solved gait
MAX_NODES = 61


@dataclass
class PlanRequest:
    """What to plan. ``None`` means free (let the optimiser choose) or the default."""

    robot: str = "amber3m"
    w1: float = 1.0
    w2: float = 1.0
    speed: float | None = None           # mean forward speed (step length / step duration), m/s
    step_length: float | None = None     # m
    step_duration: float | None = None   # s
    num_nodes: int | None = None         # collocation nodes 2N + 1 (odd), default 21
    time_limit: float = 600.0            # s of solver wall time (the paper's Atalante weights take 121-203 s cold)
    subject: dict | None = None          # exoskeleton wearer; not used by AMBER
    initial_guess: Gait | None = None    # warm start from a previous gait (same robot and nodes)

    def validate(self) -> None:
        problems = []
        if self.robot not in SUPPORTED_ROBOTS:
            problems.append(f"unknown robot {self.robot!r}; supported: {', '.join(SUPPORTED_ROBOTS)}")
        for name in ("w1", "w2"):
            value = getattr(self, name)
            if not _is_number(value) or value < 0:
                problems.append(f"{name} must be a finite number >= 0, got {value!r}")
        if _is_number(self.w1) and _is_number(self.w2) and self.w1 == 0 and self.w2 == 0:
            problems.append("w1 and w2 are both 0: the cost would be empty; make at least one positive")
        if not _is_number(self.time_limit) or self.time_limit <= 0:
            problems.append(f"time_limit must be a positive number of seconds, got {self.time_limit!r}")
        if self.num_nodes is not None and (not isinstance(self.num_nodes, (int, np.integer))
                                           or self.num_nodes < 5 or self.num_nodes % 2 == 0
                                           or self.num_nodes > MAX_NODES):
            problems.append(f"num_nodes must be an odd integer in 5..{MAX_NODES} (Hermite-Simpson knots and "
                            f"midpoints), got {self.num_nodes!r}")
        if self.robot == "amber3m":
            problems += self._amber_target_problems()
            if self.subject is not None:
                problems.append("subject is for the exoskeleton; AMBER-3M takes no subject")
        if self.robot == "atalante":
            from hzd_core.trajopt.atalante_planning import request_problems

            problems += request_problems(self)
        if self.initial_guess is not None and not isinstance(self.initial_guess, Gait):
            problems.append("initial_guess must be a hzd_core.gait.Gait")
        if problems:
            raise ValueError("invalid plan request: " + "; ".join(problems))

    def _amber_target_problems(self):
        from hzd_core.models.amber import amber_model

        bounds = amber_model().bounds
        v_low, v_high = bounds["hip_forward_velocity"]
        t_low, t_high = bounds["step_time"]
        problems = []
        checks = (("speed", self.speed, v_low, v_high, "m/s (the lab's hip forward velocity bounds)"),
                  ("step_duration", self.step_duration, t_low, t_high, "s (the lab's step time bounds)"),
                  ("step_length", self.step_length, v_low * t_low, min(v_high * t_high, 0.8),
                   "m (speed bounds x step time bounds, and the leg's reach)"))
        for name, value, low, high, unit in checks:
            if value is None:
                continue
            if not _is_number(value) or not low <= value <= high:
                problems.append(f"{name} = {value!r} is outside [{low:g}, {high:g}] {unit}")
        given = [self.speed, self.step_length, self.step_duration]
        if all(_is_number(v) for v in given):
            if abs(self.speed * self.step_duration - self.step_length) > 1e-6:
                problems.append("speed, step_length and step_duration disagree (speed x duration != length); "
                                "give at most two of them")
        elif _is_number(self.step_length) and _is_number(self.step_duration):
            speed = self.step_length / self.step_duration
            if not v_low <= speed <= v_high:
                problems.append(f"step_length / step_duration = {speed:.3g} m/s is outside [{v_low:g}, {v_high:g}]")
        elif _is_number(self.speed) and _is_number(self.step_duration):
            if self.speed * self.step_duration > 0.8:
                problems.append("speed x step_duration exceeds the 0.8 m step the leg can reach")
        return problems


@dataclass
class PlanResult:
    success: bool
    status: str
    message: str
    gait: Gait | None = None
    iterations: int = 0
    wall_time: float = 0.0
    metrics: dict = field(default_factory=dict)


def plan_gait(request: PlanRequest, progress=None) -> PlanResult:
    """Solve the gait NLP for ``request``. ``progress(iteration, objective, inf_pr, elapsed)`` per iteration.

    Raises ValueError for an invalid request (see :meth:`PlanRequest.validate`).
    """
    request.validate()
    if request.robot == "atalante":     # the 3D exoskeleton NLP (partial HZD, time phase)
        from hzd_core.trajopt.atalante_planning import plan_atalante

        return plan_atalante(request, progress)
    from hzd_core.trajopt.amber_gait import gait_problem

    start = time.perf_counter()
    num_intervals = ((request.num_nodes or default_num_nodes(request.robot)) - 1) // 2
    problem = gait_problem(num_intervals=num_intervals)
    build_time = time.perf_counter() - start
    guess = None
    if request.initial_guess is not None:
        guess = guess_from_gait(problem, request.initial_guess)
    solution = problem.solve(w1=request.w1, w2=request.w2, guess=guess, step_duration=request.step_duration,
                             step_length=request.step_length, speed=request.speed,
                             time_limit=request.time_limit, progress=progress)
    wall = time.perf_counter() - start
    metrics = gait_metrics(problem, solution)
    metrics.update(wall_time=wall, build_time=build_time, solve_time=solution.wall_time)
    failures = [f"{name} violated by {value:.2e}" for name, value in solution.residuals.items()
                if not value <= CHECK_TOLERANCE]
    failures += [f"independent {name} check off by {metrics[name]:.2e}"
                 for name in ("periodicity_error", "saltation_consistency") if not metrics[name] <= CHECK_TOLERANCE]
    if not solution.converged:
        message = f"IPOPT did not converge: {solution.status} after {solution.iterations} iterations"
        return PlanResult(False, solution.status, message, None, solution.iterations, wall, metrics)
    if failures:
        message = "IPOPT converged but the gait fails its checks: " + "; ".join(failures)
        return PlanResult(False, "checks_failed", message, None, solution.iterations, wall, metrics)
    gait = solution_to_gait(problem, solution, request, metrics)
    message = (f"converged in {solution.iterations} iterations, {wall:.2f} s: ||S_e||_2 = "
               f"{metrics['saltation_norm']:.4g}, torque cost = {metrics['torque_cost']:.4g}")
    return PlanResult(True, solution.status, message, gait, solution.iterations, wall, metrics)


AMBER_DEFAULT_NODES = 21


def warm_up(robot: str = "amber3m") -> str:
    """Ready this process for plan requests of ``robot``: load (or build) its default NLP and solve what every
    default request starts with, so that the first request pays only for what depends on it.

    AMBER: the NLP of the default node count and the first stage of the continuation (the torque-only
    gait from the reference guess, which does not depend on the weights). Atalante: nothing (its NLP
    depends on the wearer). Returns what was done, in words.
    """
    if robot != "amber3m":
        return "nothing to warm up"
    from hzd_core.trajopt.amber_gait import gait_problem

    problem = gait_problem(num_intervals=(default_num_nodes(robot) - 1) // 2)
    status = problem.warm_up()
    return f"AMBER NLP cache {problem.cache_status}, torque-only stage {status}"


def default_num_nodes(robot: str) -> int:
    """Collocation nodes of a request that names none (one definition for solves, caches and preloads)."""
    if robot == "atalante":
        from hzd_core.trajopt.atalante_gait import DEFAULT_INTERVALS

        return 2 * DEFAULT_INTERVALS + 1
    return AMBER_DEFAULT_NODES


def gait_metrics(problem, solution) -> dict:
    """Metrics computed independently of the NLP's own lifted variables where possible."""
    from hzd_core.hybrid import reset_map
    from hzd_core.saltation import amber_saltation

    model, K = problem.model, problem.num_nodes
    x_minus = np.concatenate([solution.q[:, K - 1], solution.dq[:, K - 1]])
    x_first = np.concatenate([solution.q[:, 0], solution.dq[:, 0]])
    periodicity = float(np.abs(reset_map(model, x_minus) - x_first).max())
    try:
        terms = amber_saltation(model, x_minus,
                                F_minus=np.concatenate([solution.dq[:, K - 1], solution.ddq[:, K - 1]]),
                                F_plus=np.concatenate([solution.dq[:, 0], solution.ddq[:, 0]]))
        sigma = terms.norm
        consistency = abs(solution.saltation_surrogate - _schatten(terms.S_e, problem.schatten_p))
    except (ValueError, np.linalg.LinAlgError):    # e.g. a grazing impact in an unconverged iterate
        sigma = consistency = float("nan")
    step_length = float(model.swing_foot(solution.q[:, K - 1])[0] - model.stance_foot(solution.q[:, K - 1])[0])
    return {
        "saltation_norm": sigma,
        "saltation_surrogate": solution.saltation_surrogate,
        "surrogate": f"Schatten-{2 * problem.schatten_p} norm (trace((S_e^T S_e)^{problem.schatten_p}))^"
                     f"(1/{2 * problem.schatten_p})",
        "saltation_consistency": consistency,
        "torque_cost": solution.torque_cost,
        "torque_cost_definition": "int ||u||^2 dt / (T * m * u_ref^2), u_ref = "
                                  f"{_torque_reference()} N m (time- and joint-mean squared torque)",
        "objective": solution.objective,
        "status": solution.status,
        "solver_status": solution.status,       # the same, under the name the ROS message uses
        "converged": solution.converged,
        "iterations": solution.iterations,
        "solver": "IPOPT (MUMPS, AMD ordering), exact Hessian; CasADi SX pieces mapped in MX",
        "nlp_cache": getattr(problem, "cache_status", "off"),      # hit: the NLP was loaded, not built
        "num_nodes": K,
        "step_length": step_length,
        "step_duration": solution.step_duration,
        "mean_speed": step_length / solution.step_duration,
        "max_torque": float(np.abs(solution.u).max()),
        "periodicity_error": periodicity,
        "max_constraint_violation": float(max(solution.residuals.values())),
        "output_gains": {"kp": problem.kp, "kd": problem.kd},
        "stages": solution.stages,
    }


def _schatten(matrix, p):
    from hzd_core.saltation import schatten_norm

    return schatten_norm(matrix, p)


def _torque_reference():
    from hzd_core.trajopt.amber_gait import TORQUE_REFERENCE

    return TORQUE_REFERENCE


def solution_to_gait(problem, solution, request, metrics) -> Gait:
    model = problem.model
    targets = {key: getattr(request, key) for key in ("speed", "step_length", "step_duration")
               if getattr(request, key) is not None}
    return Gait(
        robot=model.name,
        model_file=model.model_file,
        coordinates=model.coordinates,
        actuated=model.actuated,
        relabel=model.relabel,
        contact=model.contact,
        weights={"w1": float(request.w1), "w2": float(request.w2)},
        bezier_degree=solution.alpha.shape[1] - 1,
        outputs=model.actuated,
        alpha=solution.alpha,
        phase={"type": "state_linear", "variable": "linearised hip position relative to the stance foot",
               "coefficients": model.phase_coefficients.tolist(), "range": list(solution.theta_range)},
        step_duration=solution.step_duration,
        post_impact_q=solution.q[:, 0],
        post_impact_dq=solution.dq[:, 0],
        trajectory={"t": solution.time, "q": solution.q.T, "dq": solution.dq.T, "ddq": solution.ddq.T,
                    "u": solution.u.T, "contact_force": solution.contact_force.T},
        metrics=metrics,
        targets=targets,
    )


def guess_from_gait(problem, gait: Gait) -> np.ndarray:
    """Decision vector of ``problem`` initialised from a previous gait's nodes."""
    K = problem.num_nodes
    trajectory = gait.trajectory
    if np.shape(trajectory["q"])[0] != K:
        raise ValueError(f"initial_guess has {np.shape(trajectory['q'])[0]} nodes, the problem has {K}")
    layout = problem.layout
    flat = np.zeros(layout.size)
    for name in ("q", "dq", "ddq", "u"):
        layout.set(flat, name, np.asarray(trajectory[name]).T)
    if "contact_force" in trajectory:
        layout.set(flat, "lambda", np.asarray(trajectory["contact_force"]).T)
    layout.set(flat, "T", gait.step_duration)
    layout.set(flat, "alpha", gait.alpha)
    layout.set(flat, "theta", gait.phase["range"])
    return flat


def _is_number(value) -> bool:
    return isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool) \
        and math.isfinite(value)
