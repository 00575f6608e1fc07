"""Robustness evaluation of HZD gaits in simulation (ROS-free): the paper's experiments, re-run.

    from hzd_core.evaluation import evaluate_gait, Perturbation
    result = evaluate_gait(gait, terrain="step:0.02@1", steps=20, engine="mujoco",
                           perturbation=Perturbation(at_step=5, base_velocity=(0.3, 0, 0)))
    result.walked, result.steps, result.torque_squared_per_step, result.convergence_factor

* :mod:`.closed_loop`: ``evaluate_gait`` (MuJoCo or the exact hybrid model, through HzdController);
* :mod:`.poincare`: the step-to-step return map, its Jacobian at the fixed point, spectral radius;
* :mod:`.first_passage`: mean steps to failure on rough terrain of increasing amplitude;
* :mod:`.study`: the three AMBER gaits on every terrain, the results table and figures;
* :mod:`.sweep`: the w2/w1 trade-off sweep and its Pareto front;
* :mod:`.library`: gait libraries over a grid, in parallel (processes or Ray), resumable;
* :mod:`.gap`: the reality gap -- runs on a robot that differs from the model (``hzd-evaluate gap``);
  :mod:`.gap_groups` pools a study's runs per weighting over the wearers (Atalante);
* :mod:`.speed_study`: speed profiles walked with speed libraries of different weightings
  (``hzd-evaluate speed-study``);
* :mod:`.parallel`: the job runners (serial, processes, Ray) of the studies and the library.
"""

from hzd_core.evaluation.closed_loop import ENGINES, evaluate_gait
from hzd_core.evaluation.results import EvaluationResult, Perturbation, StepRecord

__all__ = ["ENGINES", "EvaluationResult", "Perturbation", "StepRecord", "evaluate_gait"]
