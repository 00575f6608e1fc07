"""``plan_gait`` for the exoskeleton: request checks and the solve -> checked Gait path (see hzd_core.planning).

    PlanRequest(robot="atalante", w1=1e-6, w2=1e6, subject={"height": 1.75, "mass": 70.0})

``subject`` is the wearer: ``height`` (m) and ``mass`` (kg), optionally ``thigh_length`` and
``shank_length`` (m; default Winter's proportions of the height); None is the empty exoskeleton.
The same success rule as AMBER's: IPOPT converged AND every constraint/bound and the independent
periodicity (and, when the surrogate is in the NLP, saltation-consistency) checks pass.
"""

from __future__ import annotations

import time

from hzd_core.atalante import library as atalante_library
from hzd_core.atalante.model import build_model
from hzd_core.atalante.problem import atalante_gait_problem
from hzd_core.flat_foot import gait as nlp
from hzd_core.flat_foot.library import DEFAULT_NUM_NODES
from hzd_core.flat_foot.plan_steps import plan_on, solve_from_library, target_problems
from hzd_core.human import HumanSubject
from hzd_core.plan_result import PlanResult

SUBJECT_KEYS = ("height", "mass", "thigh_length", "shank_length")


def subject_from_request(subject: dict | None):
    """The HumanSubject of a request's ``subject`` dict (ValueError naming what is wrong), checked against
    the exoskeleton's adjustment range."""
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


def plan_atalante(request, progress=None) -> PlanResult:
    """Solve the 3D NLP for a validated request; a PlanResult (gait only when every check passes).

    Without an ``initial_guess`` the solve starts from the nearest entry of the shipped gait library
    (:mod:`hzd_core.atalante.library`); when none fits, the file is missing or damaged (logged), or
    that solve does not give a gait that passes the checks, it is solved cold (torque-only gait first).
    """
    start = time.perf_counter()
    subject = subject_from_request(request.subject)
    num_intervals = ((request.num_nodes or DEFAULT_NUM_NODES) - 1) // 2
    problem = atalante_gait_problem(subject, num_intervals=num_intervals, with_saltation=request.w2 > 0)
    return plan_on(problem, request, progress, start, lambda solve: solve_from_library(
        problem, request.time_limit, solve,
        lambda w1, w2, targets: atalante_library.warm_start(problem, subject, w1, w2, targets), "Atalante"))


plan = plan_atalante        # the registry's name (hzd_core.planning.PLANNERS)


def default_num_nodes(robot: str = "atalante") -> int:
    """Collocation nodes of a request that names none."""
    return DEFAULT_NUM_NODES


def warm_up(robot: str = "atalante") -> str:
    """Nothing: the exoskeleton's NLP depends on the wearer, which only a request names."""
    return "nothing to warm up"
