"""RABBIT plans through the same planner as AMBER (registry entry + rabbit.yaml): hzd-plan torque-only and
robust gaits, every check of the stack passing, the gait file naming RABBIT's model (a few seconds)."""

import sys
from pathlib import Path

import numpy as np
import pytest

from hzd_core.gait import Gait
from hzd_core.hybrid import impact_event
from hzd_core.models import MODEL_FILES, model_digest
from hzd_core.planar.model import load_parameters, planar_model
from hzd_core.planning import PLANNERS, SUPPORTED_ROBOTS, PlanRequest
from hzd_core.trajopt.solve import CONVERGED_STATUSES

try:
    from hzd_planner import cli
except ImportError:   # the planner package is a sibling source folder
    sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "hzd_planner"))
    from hzd_planner import cli


@pytest.fixture(scope="module")
def gaits(tmp_path_factory):
    folder = tmp_path_factory.mktemp("rabbit")
    out = {}
    for w2 in (0, 1):
        path = folder / f"rabbit_w1_1_w2_{w2}.yaml"
        assert cli.main(["--robot", "rabbit", "--w1", "1", "--w2", str(w2), "-o", str(path), "--quiet"]) == 0
        out[w2] = Gait.load(path)
    return out


def test_rabbit_is_a_registered_planar_robot():
    assert "rabbit" in SUPPORTED_ROBOTS and PLANNERS["rabbit"] == PLANNERS["amber3m"]


def test_hzd_plan_rabbit_torque_only_and_robust(gaits):
    for w2, gait in gaits.items():
        assert gait.robot == "rabbit" and Path(gait.model_file).name == "rabbit.yaml"
        assert gait.planned_model_digest() == model_digest(MODEL_FILES["rabbit"])
        assert gait.weights == {"w1": 1.0, "w2": float(w2)}
        assert gait.metrics["status"] in CONVERGED_STATUSES
        assert gait.metrics["periodicity_error"] < 1e-6
        assert abs(gait.metrics["max_torque"]) <= 150.0 + 1e-6          # rabbit.yaml's torque limit
        # rabbit.yaml's num_nodes: the nodes a request that names none gets, so that the outputs hold to 1e-3
        assert len(gait.trajectory["t"]) == load_parameters(MODEL_FILES["rabbit"])["num_nodes"] != 21
        assert gait.metrics["output_error"] <= 1e-3
    # the saltation term does what it is for: a much smaller ||S_e||_2 than the torque-only gait's
    assert gaits[1].metrics["saltation_norm"] < 0.2 * gaits[0].metrics["saltation_norm"]


def test_rabbit_gait_is_periodic_through_rabbits_reset_map(gaits):
    """Independently of the NLP: the last node through RABBIT's reset map is the first node."""
    model = planar_model("rabbit")
    event = impact_event(model)
    for gait in gaits.values():
        q, dq = np.asarray(gait.trajectory["q"]), np.asarray(gait.trajectory["dq"])
        x_minus, x_plus = np.concatenate([q[-1], dq[-1]]), np.concatenate([q[0], dq[0]])
        assert abs(float(model.swing_foot(q[-1])[1])) < 1e-8                # on the guard
        np.testing.assert_allclose(event.reset.apply(x_minus), x_plus, atol=1e-6)


def test_rabbit_request_is_checked_against_rabbits_bounds():
    with pytest.raises(ValueError, match="speed"):
        PlanRequest(robot="rabbit", speed=1.5).validate()        # rabbit.yaml: hip speed 0.3..1.2 m/s
    PlanRequest(robot="rabbit", speed=1.1).validate()            # outside AMBER's 0.3..1 m/s, inside RABBIT's
