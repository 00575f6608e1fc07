"""A Gait message becomes a gait only if it agrees with itself on this machine's model: an edited gait
(coefficients scaled or moved, a node moved, ||S_e||_2 forged) is refused naming the figure; the
planner's gaits of both robots pass every figure, the output gains included (they travel as YAML)."""

from __future__ import annotations

from pathlib import Path

import pytest
from diagnostic_msgs.msg import KeyValue

from hzd_core.gait import Gait
from hzd_core.gait_consistency import GaitConsistencyError
from hzd_core.gait_model_check import ALL_FIGURES, check_on_model
from hzd_planner.conversions import gait_to_msg, msg_to_gait

DOCS = Path(__file__).resolve().parents[3] / "docs" / "results"
GAITS = [DOCS / "gaits" / "amber3m_w1_1_w2_1.yaml",
         DOCS / "atalante" / "gaits" / "atalante_subject1_w1_1_w2_0.001.yaml"]


@pytest.mark.parametrize("path", GAITS, ids=lambda path: path.stem)
def test_a_planned_gait_arrives_with_every_figure(path):
    back = msg_to_gait(gait_to_msg(Gait.load(path)))
    assert back.metrics["output_gains"] == {"kp": 100.0, "kd": 20.0}
    assert {figure.name for figure in check_on_model(back, complete=True)} == set(ALL_FIGURES)


def _scale(gait):
    gait.alpha = gait.alpha * 1.5


def _move_coefficient(gait):
    gait.alpha[0, 3] += 0.05


def _forge(gait):
    gait.metrics["saltation_norm"] = 1.0


def _move_node(gait):
    gait.trajectory["q"][5, 1] += 0.01          # z at one node


@pytest.mark.parametrize("path", GAITS, ids=lambda path: path.stem)
@pytest.mark.parametrize("change, figure", [(_scale, "output_error"), (_move_coefficient, "output_dynamics"),
                                            (_forge, "saltation_norm"), (_move_node, "collocation")],
                         ids=["alpha x1.5", "one coefficient +0.05 rad", "saltation_norm forged", "a node moved"])
def test_an_edited_gait_message_is_refused_naming_the_figure(path, change, figure):
    gait = Gait.load(path)
    change(gait)
    with pytest.raises(GaitConsistencyError, match=f"{figure} = "):
        msg_to_gait(gait_to_msg(gait))


def test_a_sender_that_writes_python_reprs_still_has_its_gains_read():
    message = gait_to_msg(Gait.load(GAITS[0]))
    message.extra_metrics = [item for item in message.extra_metrics if item.key != "output_gains"]
    message.extra_metrics.append(KeyValue(key="output_gains", value=str({"kp": 100.0, "kd": 20.0})))
    assert msg_to_gait(message).metrics["output_gains"] == {"kp": 100.0, "kd": 20.0}
