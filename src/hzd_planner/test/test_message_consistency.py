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

# the exoskeleton's gaits hold the joints on the outputs' polynomial (no collocation); the planar ones collocate them
COLLOCATED = set(ALL_FIGURES) - {"output_rates", "stance"}
EXACT = set(ALL_FIGURES) - {"output_dynamics", "collocation"}

DOCS = Path(__file__).resolve().parents[3] / "docs" / "results"
GAITS = [DOCS / "gaits" / "amber3m_w1_1_w2_1.yaml",
         DOCS / "atalante" / "gaits" / "atalante_subject1_w1_1_w2_0.001.yaml"]
FIGURES = {"amber3m": COLLOCATED, "atalante": EXACT}


@pytest.mark.parametrize("path", GAITS, ids=lambda path: path.stem)
def test_a_planned_gait_arrives_with_every_figure(path):
    back = msg_to_gait(gait_to_msg(Gait.load(path)))
    if back.metrics.get("output_constraint", "dynamics") == "dynamics":     # the gains of the outputs' dynamics
        assert back.metrics["output_gains"] == {"kp": 100.0, "kd": 20.0}
    assert {figure.name for figure in check_on_model(back, complete=True)} == FIGURES[back.robot]


def _scale(gait):
    gait.alpha = gait.alpha * 1.5


def _move_coefficient(gait):
    gait.alpha[0, 3] += 0.05


def _forge(gait):
    gait.metrics["saltation_norm"] = 1.0


def _move_node(gait):
    gait.trajectory["q"][5, 1] += 0.01          # z at one node


@pytest.mark.parametrize("path", GAITS, ids=lambda path: path.stem)
@pytest.mark.parametrize("change, figures", [
    (_scale, {"amber3m": "output_error", "atalante": "output_error"}),
    (_move_coefficient, {"amber3m": "output_dynamics", "atalante": "output_error"}),
    (_forge, {"amber3m": "saltation_norm", "atalante": "saltation_norm"}),
    (_move_node, {"amber3m": "collocation", "atalante": "stance"})],
    ids=["alpha x1.5", "one coefficient +0.05 rad", "saltation_norm forged", "a node moved"])
def test_an_edited_gait_message_is_refused_naming_the_figure(path, change, figures):
    gait = Gait.load(path)
    figure = figures[gait.robot]
    change(gait)
    with pytest.raises(GaitConsistencyError, match=f"{figure} = "):
        msg_to_gait(gait_to_msg(gait))


def test_a_sender_that_writes_python_reprs_still_has_its_gains_read():
    message = gait_to_msg(Gait.load(GAITS[0]))
    message.extra_metrics = [item for item in message.extra_metrics if item.key != "output_gains"]
    message.extra_metrics.append(KeyValue(key="output_gains", value=str({"kp": 100.0, "kd": 20.0})))
    assert msg_to_gait(message).metrics["output_gains"] == {"kp": 100.0, "kd": 20.0}
