"""What the planner reports of a planar-biped gait, and checks, computed apart from the NLP's own variables.

Shared by the planner (:mod:`hzd_core.planar.planning`) and the gait library's build
(:mod:`hzd_core.planar.library`), which the planner starts its solves from: a module below both.
"""

from __future__ import annotations

import numpy as np

from hzd_core.plan_result import common_metrics

DEFAULT_NUM_NODES = 21          # a parameter file without ``num_nodes``
INDEPENDENT_CHECKS = ("periodicity_error", "saltation_consistency")     # metrics held to CHECK_TOLERANCE


def model_num_nodes(model) -> int:
    """Collocation nodes of a request for ``model`` that names none: its parameter file's ``num_nodes``
    (a robot whose outputs drift more than the tolerance between 21 nodes takes more), else 21."""
    return int(model.params.get("num_nodes", DEFAULT_NUM_NODES))


def gait_metrics(problem, solution) -> dict:
    """Metrics computed independently of the NLP's own lifted variables where possible."""
    from hzd_core.hybrid import impact_event
    from hzd_core.planar.gait import TORQUE_REFERENCE
    from hzd_core.saltation import schatten_norm

    model, K = problem.model, problem.num_nodes
    event = impact_event(model)
    x_minus = np.concatenate([solution.q[:, K - 1], solution.dq[:, K - 1]])
    x_first = np.concatenate([solution.q[:, 0], solution.dq[:, 0]])
    try:
        terms = event.saltation(x_minus, np.concatenate([solution.dq[:, K - 1], solution.ddq[:, K - 1]]),
                                np.concatenate([solution.dq[:, 0], solution.ddq[:, 0]]))
        sigma = terms.norm
        consistency = abs(solution.saltation_surrogate - schatten_norm(terms.S_e, problem.schatten_p))
    except (ValueError, np.linalg.LinAlgError):    # e.g. a grazing impact in an unconverged iterate
        sigma = consistency = float("nan")
    metrics = common_metrics(problem, solution, saltation_norm=sigma, consistency=consistency,
                             periodicity=float(np.abs(event.reset.apply(x_minus) - x_first).max()),
                             torque_reference=TORQUE_REFERENCE)
    step_length = float(model.swing_foot(solution.q[:, K - 1])[0] - model.stance_foot(solution.q[:, K - 1])[0])
    metrics.update(
        solver_status=solution.status,       # the same as status, under the name the ROS message uses
        solver="IPOPT (MUMPS, AMD ordering), exact Hessian; CasADi SX pieces mapped in MX",
        nlp_cache=getattr(problem, "cache_status", "off"),      # hit: the NLP was loaded, not built
        step_length=step_length, mean_speed=step_length / solution.step_duration)
    return metrics
