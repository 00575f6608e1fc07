"""The standing placeholder gait: right format, right shape, invariant under the relabelling."""

import numpy as np
import pinocchio as pin
import pytest

from hzd_core.atalante.gaits import standing_gait
from hzd_core.atalante.model import build_model
from hzd_core.flat_foot.model import standing_posture
from hzd_core.gait import Gait


@pytest.fixture(scope="module")
def model():
    return build_model()


def test_standing_gait_has_the_papers_shape(model):
    gait = standing_gait(model)
    assert gait.phase == {"type": "time"}
    assert gait.bezier_degree == 7 and gait.alpha.shape == (12, 8)
    assert gait.outputs == list(model.actuated)
    np.testing.assert_array_equal(gait.relabel, model.relabel)
    # periodic through the reset: the outputs at the end, relabelled, are the outputs at the start
    joints = slice(6, 18)
    np.testing.assert_allclose(model.relabel[joints, joints] @ gait.alpha[:, -1], gait.alpha[:, 0])


def test_standing_gait_survives_a_file_round_trip(model, tmp_path):
    gait = standing_gait(model, step_duration=0.5)
    loaded = Gait.load(gait.save(tmp_path / "standing.yaml"))
    np.testing.assert_allclose(loaded.alpha, gait.alpha)
    assert loaded.step_duration == 0.5
    assert loaded.model_file == gait.model_file


def test_standing_posture_is_abducted_flat_and_on_the_ground(model):
    q = standing_posture(model, hip_abduction=0.05)
    index = {name: i for i, name in enumerate(model.coordinates)}
    assert q[index["right_hip_frontal"]] == -0.05 and q[index["left_hip_frontal"]] == 0.05
    pinocchio_model = model.pinocchio_model()
    data = pinocchio_model.createData()
    pin.framesForwardKinematics(pinocchio_model, data, q)
    for points in model.contact_frames.values():
        for frame in points.values():
            placement = data.oMf[pinocchio_model.getFrameId(frame)]
            # flat to within a tenth of a millimetre (see standing_posture)
            assert placement.translation[2] == pytest.approx(0.0, abs=1e-4)
            np.testing.assert_allclose(placement.rotation[:, 2], [0.0, 0.0, 1.0], atol=1e-4)   # sole normal up
    right = data.oMf[pinocchio_model.getFrameId("right_sole")].translation
    assert right[1] < -0.11                          # the abducted right foot sits outside the hip


def test_place_on_ground_shifts_only_the_height(model):
    q = model.standing_configuration()
    raised = q.copy()
    raised[2] += 0.3
    np.testing.assert_allclose(model.place_on_ground(raised), q, atol=1e-12)
