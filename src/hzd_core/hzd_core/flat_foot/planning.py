"""``plan_gait`` for a flat-foot biped of a robot file (:mod:`hzd_core.flat_foot.robot_file`): the exoskeleton's
3D NLP (:mod:`hzd_core.flat_foot.gait`) on the robot's own model and bounds.

    load_robot_file("talos_legs.robot.yaml")
    plan_gait(PlanRequest(robot="talos_legs", w1=1.0, w2=1.0))

From the nearest entry of the robot's gait library when one was built for its model as it reads now
(:mod:`hzd_core.flat_foot.library`); cold when none fits, there is none, or that solve fails a check: the
torque-only gait from a kinematic stepping guess, then the requested weights warm-started from it, through the
balanced gait for saltation-heavy weightings. ``metrics.initial_point`` says which. The same success rule as every
robot's: IPOPT converged AND every constraint, bound and independent check passes. The gait's
``metrics.robot_file`` records the robot file and URDF it was planned on (by SHA-256), which the controller
checks.
"""

from __future__ import annotations

import time

from hzd_core import robots
from hzd_core.flat_foot import gait as nlp
from hzd_core.flat_foot import library as flat_foot_library
from hzd_core.flat_foot.library import DEFAULT_NUM_NODES, gait_problem
from hzd_core.flat_foot.plan_steps import plan_on, solve_from_library, target_problems
from hzd_core.flat_foot.robot import flat_foot_model
from hzd_core.plan_result import PlanResult

__all__ = ["DEFAULT_NUM_NODES", "default_num_nodes", "gait_problem", "plan", "request_problems", "warm_up"]


def request_problems(request) -> list[str]:
    """What is wrong with a request for this robot: targets outside its NLP's bounds, a wearer."""
    model = _model(request.robot)
    problems = target_problems(request, nlp.gait_bounds(model), f"{request.robot}'s optimization_bounds")
    if request.subject is not None:
        problems.append(f"subject: robot {request.robot!r} carries no wearer (only the exoskeleton does)")
    return problems


def plan(request, progress=None) -> PlanResult:
    """Solve the 3D NLP for a validated request on the robot's model; a PlanResult."""
    start = time.perf_counter()
    problem = gait_problem(request.robot, ((request.num_nodes or DEFAULT_NUM_NODES) - 1) // 2, request.w2 > 0)
    source = problem.model.parameters["robot_file"]
    planned_on = {"robot_file": {key: source[key] for key in ("file", "sha256", "urdf", "urdf_sha256")}}
    robot = request.robot
    return plan_on(problem, request, progress, start, lambda solve: solve_from_library(
        problem, request.time_limit, solve,
        lambda w1, w2, targets: flat_foot_library.warm_start(problem, robot, w1, w2, targets), robot_label=robot),
        metrics_extra=planned_on)


def default_num_nodes(robot: str) -> int:
    """Collocation nodes of a request that names none: the family's."""
    return DEFAULT_NUM_NODES


def warm_up(robot: str) -> str:
    """Build the torque-only NLP of ``robot`` (the cold solve's first stage)."""
    problem = gait_problem(robot, (DEFAULT_NUM_NODES - 1) // 2, False)
    return f"the torque-only NLP of {robot} ({problem.build_time:.1f} s)"


def _model(robot: str):
    return flat_foot_model(str(robots.robot(robot).model_file))
