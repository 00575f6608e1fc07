"""A gait must agree with itself where it enters: every shipped gait of AMBER and Atalante and planned
RABBIT gaits pass every figure; a file edited in any part (the Bezier coefficients scaled or one of them
moved, one node moved, the reported ||S_e||_2 forged, the whole step shifted) is refused naming the
figure that failed, by ``Gait.load`` where no model is needed and on the receiving model otherwise.
Hypothesis moves one number of the file at random: every such edit is refused."""

from __future__ import annotations

import copy
from pathlib import Path

import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hzd_core.amber3m.synthetic import make_synthetic_amber_gait
from hzd_core.atalante.gaits import standing_gait
from hzd_core.gait import Gait
from hzd_core.gait_consistency import GaitConsistencyError, check_self_consistency
from hzd_core.gait_model_check import ALL_FIGURES, check_on_model
from hzd_core.planning import PlanRequest, plan_gait

# the exoskeleton's gaits hold the joints on the outputs' polynomial (no collocation); the planar ones collocate them
COLLOCATED = set(ALL_FIGURES) - {"output_rates", "stance"}
EXACT = set(ALL_FIGURES) - {"output_dynamics", "collocation"}

DOCS = Path(__file__).resolve().parents[3] / "docs" / "results"
SHIPPED = sorted(DOCS.glob("gaits/*.yaml")) + sorted(DOCS.glob("atalante/gaits/*.yaml"))
AMBER = DOCS / "gaits" / "amber3m_w1_1_w2_1.yaml"
ATALANTE = DOCS / "atalante" / "gaits" / "atalante_subject1_w1_1_w2_0.001.yaml"


def test_every_family_is_shipped():
    robots = {Gait.load(path).robot for path in SHIPPED}
    assert robots == {"amber3m", "atalante"} and len(SHIPPED) >= 30


@pytest.mark.parametrize("path", SHIPPED, ids=lambda path: path.stem)
def test_a_shipped_gait_passes_every_figure(path):
    gait = Gait.load(path)
    figures = check_on_model(gait, complete=True)
    assert {figure.name for figure in figures} == (EXACT if gait.robot == "atalante" else COLLOCATED)
    assert all(figure.passed for figure in figures)


@pytest.fixture(scope="module")
def rabbit_gaits():
    results = [plan_gait(PlanRequest(robot="rabbit", w1=1.0, w2=w2)) for w2 in (0.0, 1.0)]
    assert all(result.success for result in results), [result.message for result in results]
    return [result.gait for result in results]


def test_planned_rabbit_gaits_pass_every_figure(rabbit_gaits, tmp_path):
    for i, gait in enumerate(rabbit_gaits):
        loaded = Gait.load(gait.save(tmp_path / f"rabbit_{i}.yaml"))
        assert {figure.name for figure in check_on_model(loaded, complete=True)} == COLLOCATED


def test_synthetic_gaits_are_checked_on_what_they_carry():
    """No gains, forces or norm: the model-free figures only (and no model is built for them)."""
    for gait in (make_synthetic_amber_gait(), standing_gait()):
        assert {figure.name for figure in check_on_model(gait)} == {"post_impact", "step_duration", "output_error"}
        with pytest.raises(GaitConsistencyError, match="cannot be checked"):
            check_on_model(gait, complete=True)


# ---------------------------------------------------------------- edits
def _scale_alpha(data):
    data["bezier"]["alpha"] = (np.array(data["bezier"]["alpha"]) * 1.5).tolist()


def _move_coefficient(data):
    data["bezier"]["alpha"][1][2] += 0.05


def _forge_norm(data):
    data["metrics"]["saltation_norm"] *= 0.5


def _move_node(data):
    data["trajectory"]["q"][7][0] += 0.01            # x: in no output, no phase, no dynamics


def _move_joint(data):
    data["trajectory"]["q"][7][-1] += 0.01


def _move_torque(data):
    data["trajectory"]["u"][5][1] += 1.0


def _move_force(data):
    data["trajectory"]["contact_force"][5][1] += 5.0


def _shift_step(data):
    """The whole step 1 cm forward: every node consistent with its neighbours, but not where the reset puts it."""
    for row in data["trajectory"]["q"]:
        row[0] += 0.01
    data["post_impact"]["q"][0] += 0.01


def _longer_step(data):
    data["step_duration"] *= 1.1


EDITS = {
    "alpha x1.5": (_scale_alpha, "output_error"),
    "one coefficient +0.05 rad": (_move_coefficient, "output_dynamics"),
    "saltation_norm halved": (_forge_norm, "saltation_norm"),
    "a node's x +1 cm": (_move_node, "collocation"),
    "a node's joint +0.01 rad": (_move_joint, "output_dynamics"),
    "a node's torque +1 N m": (_move_torque, "dynamics_residual"),
    "a node's contact force +5 N": (_move_force, "dynamics_residual"),
    "the step shifted 1 cm": (_shift_step, "periodicity"),
    "step_duration +10 %": (_longer_step, "step_duration"),
}
# where the joints are the outputs' polynomial (the exoskeleton's gaits) no output dynamics and no collocation are
# checked: these edits fail the outputs themselves, or the stance sole that the NLP holds at every node
EXACT_EDITS = {**EDITS, "one coefficient +0.05 rad": (_move_coefficient, "output_error"),
               "a node's x +1 cm": (_move_node, "stance"), "a node's joint +0.01 rad": (_move_joint, "output_error")}


def edited(path: Path, edit, tmp_path: Path) -> Path:
    data = yaml.safe_load(path.read_text())
    edit(data)
    target = tmp_path / path.name
    target.write_text(yaml.safe_dump(data, sort_keys=False))
    return target


def load_and_check(path: Path) -> None:
    check_on_model(Gait.load(path), complete=True)


@pytest.mark.parametrize("source", [AMBER, ATALANTE], ids=["amber", "atalante"])
@pytest.mark.parametrize("name", list(EDITS))
def test_an_edit_is_refused_naming_the_figure(source, name, tmp_path):
    edit, figure = (EXACT_EDITS if source == ATALANTE else EDITS)[name]
    with pytest.raises(GaitConsistencyError, match=f"{figure} = "):
        load_and_check(edited(source, edit, tmp_path))


def test_the_model_free_figures_refuse_at_load(tmp_path):
    """Gait.load itself refuses what needs no model: the outputs, the start, the step's duration."""
    for name in ("alpha x1.5", "one coefficient +0.05 rad", "a node's joint +0.01 rad", "step_duration +10 %"):
        edit, figure = EDITS[name]
        with pytest.raises(GaitConsistencyError, match=f"{figure} = .*tolerance"):
            Gait.load(edited(AMBER, edit, tmp_path))


def test_the_refusal_names_value_and_tolerance(tmp_path):
    with pytest.raises(GaitConsistencyError) as refused:
        load_and_check(edited(AMBER, EDITS["saltation_norm halved"][0], tmp_path))
    message = str(refused.value)
    assert "saltation_norm = 0.5 relative (reported 2.24896, recomputed 4.49792) (tolerance 1e-06)" in message


def test_the_receiving_model_is_the_one_given(tmp_path):
    """The same gait on a model with a heavier torso (the controller's robot_model): its dynamics disagree."""
    gait = Gait.load(AMBER)
    model = yaml.safe_load(Path(gait.model_file).read_text())
    model["torso"]["mass"] *= 1.2
    heavier = tmp_path / "amber3m_heavier.yaml"
    heavier.write_text(yaml.safe_dump(model))
    with pytest.raises(GaitConsistencyError, match="dynamics_residual = "):
        check_on_model(gait, heavier)
    check_on_model(gait, gait.model_file)


# ---------------------------------------------------------------- any one number moved
REFERENCE = yaml.safe_load(AMBER.read_text())
ARRAYS = [("bezier", "alpha"), ("trajectory", "q"), ("trajectory", "dq"), ("trajectory", "ddq"),
          ("trajectory", "u"), ("trajectory", "contact_force"), ("post_impact", "q"), ("post_impact", "dq")]


@st.composite
def one_number_moved(draw):
    section, key = draw(st.sampled_from(ARRAYS))
    values = np.array(REFERENCE[section][key], dtype=float)
    index = tuple(draw(st.integers(0, size - 1)) for size in values.shape)
    step = draw(st.floats(1e-3, 0.1)) * draw(st.sampled_from([-1.0, 1.0]))
    return section, key, index, step


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(change=one_number_moved())
def test_any_number_moved_by_a_milliradian_or_more_is_refused(tmp_path, change):
    section, key, index, step = change
    data = copy.deepcopy(REFERENCE)
    values = np.array(data[section][key], dtype=float)
    values[index] += step
    data[section][key] = values.tolist()
    path = tmp_path / "moved.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    with pytest.raises(GaitConsistencyError, match="disagrees with itself"):
        load_and_check(path)


def test_check_self_consistency_is_what_gait_load_runs():
    gait = Gait.load(AMBER)
    assert {figure.name for figure in check_self_consistency(gait)} == {
        "post_impact", "step_duration", "output_error", "output_dynamics", "output_start"}
