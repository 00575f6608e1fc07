"""What every flat-foot robot file's gait must show (TALOS's legs, the test's own biped): planned cold on the
robot file, verified by Pinocchio on the original URDF, and walked 20 steps in MuJoCo."""

import numpy as np

from hzd_core.evaluation.closed_loop import evaluate_gait
from hzd_core.flat_foot.robot_file import verify_gait


def assert_cold_gait_verified_on_urdf(loaded, gait) -> dict:
    """The gait is the robot file's, solved cold, and Pinocchio's figures on the URDF are the solver's tolerance."""
    assert gait.robot == loaded.robot.name
    assert gait.metrics["initial_point"].startswith("torque-only gait (cold")
    assert gait.metrics["robot_file"]["urdf_sha256"] == loaded.source.urdf_sha256
    figures = verify_gait(loaded.source, gait)
    assert figures["locked_at_zero"] == []
    assert figures["dynamics_residual"] < 1e-6
    assert figures["stance_acceleration"] < 1e-6
    assert figures["guard_height"] < 1e-9 and figures["guard_flatness"] < 1e-9
    assert figures["periodicity"] < 1e-6
    assert figures["saltation_difference"] < 1e-6
    return figures


def assert_walks_twenty_steps(gait) -> None:
    """20 steps in MuJoCo at the robot file's controller settings, each about the gait's step time."""
    result = evaluate_gait(gait, steps=20)
    assert result.walked, result.failure
    durations = [record.duration for record in result.records[1:]]
    assert np.allclose(durations, gait.step_duration, rtol=0.1)
