"""The planar point-foot family's speed-library recipe (:mod:`hzd_core.trajopt.speed_library`): the planar NLP,
free step duration, each entry from the continuation's start."""

from __future__ import annotations

from hzd_core.gait import Gait
from hzd_core.planar import planning as planar_planning
from hzd_core.planar.gait import gait_problem
from hzd_core.planar.metrics import INDEPENDENT_CHECKS, gait_metrics, model_num_nodes
from hzd_core.planar.model import planar_model
from hzd_core.planning import PlanRequest
from hzd_core.trajopt.solve import GaitSolution
from hzd_core.trajopt.speed_library import DEFAULT_SPACING, Start


class PlanarSpeeds:
    """AMBER-3M and RABBIT: the planar NLP, free step duration, the continuation's start."""

    default_weights = (1.0, 1.0)
    default_spacing = DEFAULT_SPACING
    wearers = False
    # the fraction of a step's speed error the next step keeps on a fixed gait (gait_blend.SpeedRegulator):
    # AMBER-3M in MuJoCo 0.5-0.7 after a switch to a faster gait; RABBIT's is not measured (ASSUMPTION: as AMBER's)
    step_carry = 0.65

    def __init__(self, robot: str):
        self.robot = robot

    def speed_bounds(self) -> tuple[float, float]:
        low, high = planar_model(self.robot).bounds["hip_forward_velocity"]
        return float(low), float(high)

    def first_speed(self, speeds) -> float:
        return sorted(speeds)[len(speeds) // 2]

    def targets(self, speed: float) -> dict:
        return {"step_duration": None, "step_length": None, "speed": float(speed)}

    def problem(self, subject, w2: float):
        model = planar_model(self.robot)
        return gait_problem(model, num_intervals=(model_num_nodes(model) - 1) // 2)

    def first_start(self, problem, subject, w1: float, w2: float) -> Start | None:
        return None             # the continuation from the torque-only gait

    def solve(self, problem, w1: float, w2: float, targets: dict, start: Start | None) -> GaitSolution:
        if start is None:
            return problem.solve(w1=w1, w2=w2, **targets)
        return problem.solve(w1=w1, w2=w2, **targets, guess=start.guess, multipliers=start.multipliers,
                             kappa=start.kappa)

    def metrics(self, problem, solution) -> dict:
        return gait_metrics(problem, solution)

    def independent_checks(self, metrics: dict):
        return INDEPENDENT_CHECKS

    def measures(self, problem, x) -> dict:
        theta = problem.layout.get(x, "theta")
        return {"theta_range": (float(theta[0]), float(theta[1]))}

    def gait(self, problem, solution, w1: float, w2: float, targets: dict, metrics: dict) -> Gait:
        request = PlanRequest(robot=self.robot, w1=w1, w2=w2, **targets)
        return planar_planning.solution_to_gait(problem, solution, request, metrics)
