"""What every robot's planner returns, and the one rule for when a solve is a gait (robot-agnostic).

``PlanResult.success`` is True only when IPOPT converged AND the solution passes its checks: every
constraint group and the variable bounds within ``CHECK_TOLERANCE``, and the independent checks the
robot's metrics carry (periodicity through the reset map, saltation consistency). The robot planners
(:mod:`hzd_core.planar.planning`, :mod:`hzd_core.atalante.planning`) build on it;
:mod:`hzd_core.planning` dispatches to them by robot.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

CHECK_TOLERANCE = 1e-6          # feasibility of every constraint / bound of the solved gait

# How a gait NLP holds its outputs at the nodes (:mod:`hzd_core.flat_foot.gait`): their dynamics
# ddy + kd dy + kp y = 0, y = 0 itself ("position"), or y = dy = ddy = 0 ("exact": the actuated joints are the
# Bezier polynomial at every node and the stance holds the rest, nothing is collocated)
OUTPUT_CONSTRAINTS = ("dynamics", "position", "exact")
IMPOSED_OUTPUTS = ("position", "exact")


@dataclass
class PlanResult:
    success: bool
    status: str
    message: str
    gait: object | None = None          # a hzd_core.gait.Gait when success
    iterations: int = 0
    wall_time: float = 0.0
    metrics: dict = field(default_factory=dict)


def checked_result(solution, metrics: dict, independent_checks, make_gait, wall: float) -> PlanResult:
    """The PlanResult of a solve: a gait (``make_gait()``) only when it converged and passes every check.

    ``independent_checks``: the names of the metrics that must be within ``CHECK_TOLERANCE``.
    """
    failures = check_failures(solution, metrics, independent_checks)
    if not solution.converged:
        message = f"IPOPT did not converge: {solution.status} after {solution.iterations} iterations"
        return PlanResult(False, solution.status, message, None, solution.iterations, wall, metrics)
    if failures:
        message = "IPOPT converged but the gait fails its checks: " + "; ".join(failures)
        return PlanResult(False, "checks_failed", message, None, solution.iterations, wall, metrics)
    message = (f"converged in {solution.iterations} iterations, {wall:.2f} s: ||S_e||_2 = "
               f"{metrics['saltation_norm']:.4g}, torque cost = {metrics['torque_cost']:.4g}")
    return PlanResult(True, solution.status, message, make_gait(), solution.iterations, wall, metrics)


def check_failures(solution, metrics: dict, independent_checks) -> list[str]:
    """The constraint groups, bounds and independent checks a solve fails (empty when it passes them)."""
    failures = [f"{name} violated by {value:.2e}" for name, value in solution.residuals.items()
                if not value <= CHECK_TOLERANCE]
    failures += [f"independent {name} check off by {metrics[name]:.2e}" for name in independent_checks
                 if not metrics[name] <= CHECK_TOLERANCE]
    return failures


def request_targets(request) -> dict:
    """The targets a request names (speed, step length, step duration), as a gait file records them."""
    return {key: getattr(request, key) for key in ("speed", "step_length", "step_duration")
            if getattr(request, key) is not None}


def guess_from_nodes(problem, gait) -> np.ndarray:
    """A decision vector of ``problem`` initialised from a previous gait's nodes, step duration and
    Bezier coefficients (the robot's planner adds what else its NLP has: phase range, lifted blocks)."""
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
    return flat


def common_metrics(problem, solution, *, saltation_norm, consistency, periodicity, torque_reference) -> dict:
    """The metrics every gait file carries (the robot's planner adds its own)."""
    p = problem.schatten_p
    return {
        "saltation_norm": saltation_norm,
        "saltation_surrogate": solution.saltation_surrogate,
        "surrogate": f"Schatten-{2 * p} norm (trace((S_e^T S_e)^{p}))^(1/{2 * p})",
        "saltation_consistency": consistency,
        "torque_cost": solution.torque_cost,
        "torque_cost_definition": "int ||u||^2 dt / (T * m * u_ref^2), u_ref = "
                                  f"{torque_reference} N m (time- and joint-mean squared torque)",
        "objective": solution.objective,
        "status": solution.status,
        "converged": solution.converged,
        "iterations": solution.iterations,
        "num_nodes": problem.num_nodes,
        "step_duration": solution.step_duration,
        "max_torque": float(np.abs(solution.u).max()),
        "periodicity_error": periodicity,
        "max_constraint_violation": float(max(solution.residuals.values())),
        "stages": solution.stages,
        # how the NLP held the outputs (gait_consistency checks the gait by it): their dynamics and its gains,
        # or the outputs themselves at every node
        **({"output_constraint": problem.output_constraint}
           if getattr(problem, "output_constraint", "dynamics") in IMPOSED_OUTPUTS
           else {"output_gains": {"kp": problem.kp, "kd": problem.kd}}),
    }


def is_number(value) -> bool:
    """A finite real number (not a bool): what a request's weights, targets and limits must be."""
    return isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool) \
        and math.isfinite(value)
