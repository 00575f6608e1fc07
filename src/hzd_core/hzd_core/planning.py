"""Gait planning API: request -> HZD gait NLP -> checked, self-describing Gait.

    from hzd_core.planning import PlanRequest, PlanResult, plan_gait, SUPPORTED_ROBOTS
    request = PlanRequest(robot="amber3m", w1=1.0, w2=1.0)
    request.validate()                       # ValueError that says what to fix
    result = plan_gait(request, progress=print_progress)
    if result.success:
        result.gait.save("gait.yaml")

``result.success`` is True only when IPOPT converged AND the independent checks pass
(periodicity through the reset map, collocation defects, guard, every bound; :mod:`hzd_core.plan_result`).
A failed or unconverged solve is ``success=False`` with ``gait=None``: a half-solved gait is never returned.

Each robot's planner is the module its registry descriptor names (:mod:`hzd_core.robots`; ``default_num_nodes(robot)``,
``request_problems(request)``, ``plan(request, progress)``, ``warm_up(robot)``); this module knows no robot.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hzd_core import robots
from hzd_core.gait import Gait
from hzd_core.plan_result import CHECK_TOLERANCE, PlanResult, is_number
from hzd_core.robots import DEFAULT_ROBOT

# The planner module of each robot, by the name its gait files carry (a view of the robot registry).
# Imported on first use, so that a process planning for one robot never loads another's NLP.
PLANNERS = robots.RobotTable(lambda descriptor: descriptor.planner)
SUPPORTED_ROBOTS = robots.robot_names()
MAX_NODES = 61
__all__ = ["CHECK_TOLERANCE", "PLANNERS", "SUPPORTED_ROBOTS", "PlanRequest", "PlanResult", "default_num_nodes",
           "plan_gait", "robot_planner", "warm_up"]


def robot_planner(robot: str):
    """The planner module of ``robot`` (ValueError for a robot no planner is registered for)."""
    if not robots.is_known(robot):
        raise ValueError(f"unknown robot {robot!r}; supported: {', '.join(robots.robot_names())}")
    return robots.robot(robot).planner_module()


@dataclass
class PlanRequest:
    """What to plan. ``None`` means free (let the optimiser choose) or the default."""

    robot: str = DEFAULT_ROBOT
    w1: float = 1.0
    w2: float = 1.0
    speed: float | None = None           # mean forward speed (step length / step duration), m/s
    step_length: float | None = None     # m
    step_duration: float | None = None   # s
    num_nodes: int | None = None         # collocation nodes 2N + 1 (odd), default the robot's (default_num_nodes)
    time_limit: float = 600.0            # s of solver wall time (the paper's Atalante weights take 121-203 s cold)
    subject: dict | None = None          # exoskeleton wearer; not used by AMBER
    initial_guess: Gait | None = None    # warm start from a previous gait (same robot and nodes)

    def validate(self) -> None:
        problems = []
        known = robots.is_known(self.robot)
        if not known:
            problems.append(f"unknown robot {self.robot!r}; supported: {', '.join(robots.robot_names())}")
        for name in ("w1", "w2"):
            value = getattr(self, name)
            if not is_number(value) or value < 0:
                problems.append(f"{name} must be a finite number >= 0, got {value!r}")
        if is_number(self.w1) and is_number(self.w2) and self.w1 == 0 and self.w2 == 0:
            problems.append("w1 and w2 are both 0: the cost would be empty; make at least one positive")
        if not is_number(self.time_limit) or self.time_limit <= 0:
            problems.append(f"time_limit must be a positive number of seconds, got {self.time_limit!r}")
        if self.num_nodes is not None and (not isinstance(self.num_nodes, (int, np.integer))
                                           or self.num_nodes < 5 or self.num_nodes % 2 == 0
                                           or self.num_nodes > MAX_NODES):
            problems.append(f"num_nodes must be an odd integer in 5..{MAX_NODES} (Hermite-Simpson knots and "
                            f"midpoints), got {self.num_nodes!r}")
        if known:
            problems += robot_planner(self.robot).request_problems(self)
        if self.initial_guess is not None and not isinstance(self.initial_guess, Gait):
            problems.append("initial_guess must be a hzd_core.gait.Gait")
        if problems:
            raise ValueError("invalid plan request: " + "; ".join(problems))


def plan_gait(request: PlanRequest, progress=None) -> PlanResult:
    """Solve the gait NLP for ``request``. ``progress(iteration, objective, inf_pr, elapsed)`` per iteration.

    Raises ValueError for an invalid request (see :meth:`PlanRequest.validate`).
    """
    request.validate()
    return robot_planner(request.robot).plan(request, progress)


def warm_up(robot: str = DEFAULT_ROBOT) -> str:
    """Ready this process for plan requests of ``robot`` (e.g. load its default NLP and solve what every default
    request starts with), so that the first request pays only for what depends on it. Returns what was done."""
    return robot_planner(robot).warm_up(robot)


def default_num_nodes(robot: str) -> int:
    """Collocation nodes of a request that names none (one definition for solves, caches and preloads); a robot
    without a planner gets the default robot's (its request is refused later, by validation)."""
    known = robot if robots.is_known(robot) else DEFAULT_ROBOT
    return robot_planner(known).default_num_nodes(known)
