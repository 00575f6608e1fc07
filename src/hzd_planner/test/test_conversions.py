"""Gait <-> hzd_interfaces/Gait: nothing is lost on the way: the wearer, the contact forces,
the planning model's content hash; a message from another machine names a model path that is not here."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from hzd_core.gait import Gait
from hzd_core.models import MODEL_FILES, model_digest
from hzd_planner.conversions import gait_to_msg, msg_to_gait

DOCS = Path(__file__).resolve().parents[3] / "docs" / "results"
GAITS = [DOCS / "gaits" / "amber3m_w1_1_w2_1.yaml",
         DOCS / "atalante" / "gaits" / "atalante_subject1_w1_1_w2_0.001.yaml"]


@pytest.mark.parametrize("path", GAITS, ids=lambda path: path.stem)
def test_round_trip_keeps_everything_the_controller_and_analysis_use(path):
    gait = Gait.load(path)
    back = msg_to_gait(gait_to_msg(gait))
    assert back.robot == gait.robot and back.targets == gait.targets
    assert back.model_sha256 == model_digest(MODEL_FILES[gait.robot])
    for key, values in gait.trajectory.items():
        np.testing.assert_allclose(back.trajectory[key], np.asarray(values).reshape(back.trajectory[key].shape))
    np.testing.assert_allclose(back.alpha, gait.alpha)
    assert back.step_duration == gait.step_duration and back.phase["type"] == gait.phase["type"]


def test_a_wearers_gait_keeps_its_wearer():
    gait = Gait.load(GAITS[1])
    assert gait.targets.get("subject"), "the study's gait names its wearer"
    assert msg_to_gait(gait_to_msg(gait)).targets["subject"] == gait.targets["subject"]


def test_a_message_from_another_machine_uses_this_machines_model():
    message = gait_to_msg(Gait.load(GAITS[0]))
    message.model_file = "/home/someone/workstation/src/hzd_core/hzd_core/models/amber3m.yaml"
    gait = msg_to_gait(message)
    assert Path(gait.model_file) == MODEL_FILES["amber3m"]
    assert gait.planned_model_digest() == model_digest(MODEL_FILES["amber3m"])


def test_a_truncated_message_is_refused_with_a_message():
    message = gait_to_msg(Gait.load(GAITS[0]))
    message.u = message.u[:-3]
    with pytest.raises(ValueError, match="u has"):
        msg_to_gait(message)


def test_the_robot_file_a_gait_was_planned_on_travels_in_the_messages_own_fields():
    gait = Gait.load(GAITS[0])
    gait.metrics["robot_file"] = {"file": "/lab/mybot.robot.yaml", "sha256": "ab" * 32,
                                  "urdf": "/lab/mybot.urdf", "urdf_sha256": "cd" * 32}
    message = gait_to_msg(gait)
    assert (message.robot_file, message.robot_file_sha256, message.urdf, message.urdf_sha256) == (
        "/lab/mybot.robot.yaml", "ab" * 32, "/lab/mybot.urdf", "cd" * 32)
    assert "robot_file" not in {item.key for item in message.extra_metrics}
    assert msg_to_gait(message).metrics["robot_file"] == gait.metrics["robot_file"]


def test_a_packaged_robots_gait_has_no_robot_file():
    message = gait_to_msg(Gait.load(GAITS[0]))
    assert (message.robot_file, message.robot_file_sha256, message.urdf, message.urdf_sha256) == ("",) * 4
    assert "robot_file" not in msg_to_gait(message).metrics
