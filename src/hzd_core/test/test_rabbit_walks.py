"""RABBIT's planned gait walks 20 steps in MuJoCo (built from rabbit.yaml) through the controller node's
HzdController, the same closed loop as `hzd-evaluate run` (hzd_core.evaluation.closed_loop.evaluate_gait)."""

import numpy as np
import pytest

from hzd_core.evaluation.closed_loop import evaluate_gait
from hzd_core.evaluation.engines import MujocoEngine, make_engine
from hzd_core.planar.model import planar_model
from hzd_core.planning import PlanRequest, plan_gait


@pytest.fixture(scope="module")
def gait():
    result = plan_gait(PlanRequest(robot="rabbit", w1=1.0, w2=1.0))
    assert result.success, result.message
    return result.gait


def test_mujoco_engine_is_rabbits_model(gait):
    engine = make_engine("mujoco", gait, "flat")
    assert isinstance(engine, MujocoEngine)
    model = planar_model("rabbit")
    assert engine.sim.model.nu == 4
    # the MuJoCo bodies carry rabbit.yaml's masses (32 kg in all), not AMBER's
    assert float(np.sum(engine.sim.model.body_mass)) == pytest.approx(model.total_mass)


def test_rabbit_walks_20_steps_in_mujoco(gait):
    result = evaluate_gait(gait, terrain="flat", steps=20, engine="mujoco")
    assert result.walked, result.failure
    assert result.steps == 20


def test_ideal_controller_and_return_map_use_rabbits_model(gait):
    """The exact hybrid model's evaluations take the gait's robot (they used AMBER's model before)."""
    from hzd_core.evaluation.ideal import IdealController
    from hzd_core.evaluation.poincare import poincare_analysis

    assert IdealController(gait).field.model is planar_model("rabbit")
    result = evaluate_gait(gait, terrain="flat", steps=3, engine="hybrid", controller="ideal")
    assert result.walked, result.failure
    poincare = poincare_analysis(gait)
    assert poincare.fixed_point_residual < 1e-8 and poincare.spectral_radius < 1.0     # 0.58: a stable gait
