"""What every flat-foot robot file's gait must show (TALOS's legs, the test's own biped; Bolt's point feet too):
planned cold on the robot file, verified by Pinocchio on the original URDF, and walked 20 steps in MuJoCo."""

from pathlib import Path

import numpy as np
import pytest

from hzd_core import robots
from hzd_core.evaluation.closed_loop import evaluate_gait
from hzd_core.flat_foot.robot_file import verify_gait
from hzd_core.models.robot_files import load_robot_file
from hzd_core.planning import PlanRequest, plan_gait

PUBLISHED = Path(__file__).resolve().parents[1] / "src" / "hzd_core" / "hzd_core" / "models" / "published"


def published_robot(file_name: str, name: str):
    """A module fixture: the published robot file ``file_name`` loaded (its derived file in a temporary folder),
    unregistered after the module."""
    @pytest.fixture(scope="module")
    def loaded(tmp_path_factory):
        loaded = load_robot_file(PUBLISHED / file_name, directory=tmp_path_factory.mktemp("derived"))
        yield loaded
        robots.unregister(name)
    return loaded


def planned_gait(name: str, w1: float, w2: float):
    """A module fixture: the robot's gait for (w1, w2), planned once (after ``loaded``)."""
    @pytest.fixture(scope="module")
    def gait(loaded):
        result = plan_gait(PlanRequest(robot=name, w1=w1, w2=w2))
        assert result.success, result.message
        return result.gait
    return gait


def assert_cold_gait_verified_on_urdf(loaded, gait) -> dict:
    """The gait is the robot file's, solved cold, and Pinocchio's figures on the URDF are the solver's tolerance."""
    assert gait.robot == loaded.robot.name
    assert gait.metrics["initial_point"].startswith("torque-only gait (cold")
    assert gait.metrics["robot_file"]["urdf_sha256"] == loaded.source.urdf_sha256
    figures = verify_gait(loaded.source, gait)
    assert figures["locked_at_zero"] == []
    assert figures["dynamics_residual"] < 1e-6
    assert figures["stance_acceleration"] < 1e-6
    assert figures["guard_height"] < 1e-9
    if gait.contact["type"] == "flat_foot":         # a sole lands flat; a point foot at any angle
        assert figures["guard_flatness"] < 1e-9
    assert figures["periodicity"] < 1e-6
    assert figures["saltation_difference"] < 1e-6
    return figures


def assert_walks_twenty_steps(gait) -> None:
    """20 steps in MuJoCo at the robot file's controller settings, each about the gait's step time."""
    result = evaluate_gait(gait, steps=20)
    assert result.walked, result.failure
    durations = [record.duration for record in result.records[1:]]
    assert np.allclose(durations, gait.step_duration, rtol=0.1)
