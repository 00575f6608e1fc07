"""The exoskeleton's speed-library recipe (:mod:`hzd_core.trajopt.speed_library`): per wearer, the 3D NLP at the
default step duration, each entry from the packaged exoskeleton gait library."""

from __future__ import annotations

from hzd_core.atalante import library as atalante_library
from hzd_core.atalante.problem import atalante_gait_problem
from hzd_core.flat_foot import gait as exo
from hzd_core.gait import Gait
from hzd_core.trajopt.solve import GaitSolution
from hzd_core.trajopt.speed_library import Start


class ExoskeletonSpeeds:
    """Atalante per wearer: the 3D NLP at the default step duration, from the packaged exoskeleton library."""

    default_weights = (1.0, 1e-3)
    default_spacing = 0.025         # m/s between entries: 0.02 m of step length at 0.8 s
    wearers = True
    # the empty exoskeleton in MuJoCo overshoots a new speed rather than lags (0.294 then 0.369 m/s after a
    # switch from 0.25 to 0.35): no carry-over to correct, and AMBER's 0.65 made it fall in 3 of 3 runs
    step_carry = 0.0
    step_duration = exo.DEFAULT_STEP_DURATION

    def __init__(self, robot: str):
        self.robot = robot

    def speed_bounds(self) -> tuple[float, float]:
        (v_low, v_high), (l_low, l_high) = exo.SPEED_RANGE, exo.STEP_LENGTH_RANGE
        return max(v_low, l_low / self.step_duration), min(v_high, l_high / self.step_duration)

    def first_speed(self, speeds) -> float:
        """The speed of the packaged library's gaits (its default step), where the first start is nearest."""
        default = exo.DEFAULT_STEP_LENGTH / exo.DEFAULT_STEP_DURATION
        return min(speeds, key=lambda speed: abs(speed - default))

    def targets(self, speed: float) -> dict:
        return {"step_duration": self.step_duration, "step_length": None, "speed": float(speed)}

    def problem(self, subject, w2: float):
        # spelled as the planner asks for it: one cached NLP per wearer in a process that also plans
        return atalante_gait_problem(subject, num_intervals=exo.DEFAULT_INTERVALS, with_saltation=w2 > 0)

    def first_start(self, problem, subject, w1: float, w2: float) -> Start | None:
        duration, length, speed = problem.default_targets()
        warm, _ = atalante_library.warm_start(problem, subject, w1, w2,
                                              {"step_duration": duration, "step_length": length, "speed": speed})
        return None if warm is None else Start(warm.guess, warm.multipliers)

    def solve(self, problem, w1: float, w2: float, targets: dict, start: Start | None) -> GaitSolution:
        if start is None:
            return problem.solve(w1=w1, w2=w2, **targets)       # the planner's cold path
        return problem.solve(w1=w1, w2=w2, **targets, guess=start.guess, multipliers=start.multipliers,
                             from_neighbour=True)

    def metrics(self, problem, solution) -> dict:
        return exo.flat_foot_gait_metrics(problem, solution)

    def independent_checks(self, metrics: dict):
        return exo.independent_checks(metrics)

    def measures(self, problem, x) -> dict:
        return {"step_length": float(problem.step_length_fn(x))}

    def gait(self, problem, solution, w1: float, w2: float, targets: dict, metrics: dict) -> Gait:
        given = {key: value for key, value in targets.items() if value is not None}
        return exo.solution_to_gait(problem, solution, weights={"w1": w1, "w2": w2}, metrics=metrics, targets=given)
