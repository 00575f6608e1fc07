"""The 3D NLP's three ways of holding the outputs at the nodes: their dynamics (ddy + kd dy + kp y = 0, the outputs
drift by the transcription's error), the outputs themselves (y = 0 at every node), or the joints as the outputs'
polynomial (y = dy = ddy = 0 at every node, the stance sole's pose fixing the floating base): the exoskeleton's
torque-only gait planned each way, checked by the figures each way promises, and a bad choice refused."""

import copy

import numpy as np
import pytest

from hzd_core.atalante.model import build_model, load_parameters
from hzd_core.flat_foot import gait as nlp
from hzd_core.gait_consistency import GaitConsistencyError, NodeOutputs, check_self_consistency
from hzd_core.gait_model_check import check_on_model


def exoskeleton(output_constraint: str):
    parameters = load_parameters()
    parameters["optimization_bounds"] = {"output_constraint": output_constraint}
    return build_model(parameters=parameters)


def planned_gait(output_constraint: str):
    problem = nlp.FlatFootGaitProblem(exoskeleton(output_constraint), with_saltation=False)
    solution = problem.solve(w1=1.0, w2=0.0)
    assert not nlp.solution_failures(problem, solution)
    metrics = nlp.flat_foot_gait_metrics(problem, solution)
    return nlp.solution_to_gait(problem, solution, weights={"w1": 1.0, "w2": 0.0}, metrics=metrics)


@pytest.fixture(scope="module")
def gaits():
    return {mode: planned_gait(mode) for mode in ("dynamics", "position", "exact")}


def test_imposed_outputs_pass_through_every_node(gaits):
    gait = gaits["position"]
    figures = {figure.name: figure for figure in check_self_consistency(gait)}
    assert gait.metrics["output_constraint"] == "position" and "output_gains" not in gait.metrics
    # cold, it starts from the gait whose output dynamics hold at the nodes
    assert [stage["output_constraint"] for stage in gait.metrics["stages"]] == ["dynamics", "position"]
    assert gait.metrics["output_error"] < 1e-9
    assert figures["output_error"].tolerance <= 1e-6 and "output_dynamics" not in figures
    assert {figure.name for figure in check_on_model(gait, complete=True)} >= {"collocation", "dynamics_residual",
                                                                               "periodicity", "output_start"}


def test_imposed_positions_leave_the_velocities_off_the_nodes(gaits):
    # the controller's reference velocity b'(t) against the planned joints' before the impact: off by 1.9 rad/s
    outputs = NodeOutputs(gaits["position"])
    assert np.abs(outputs.y).max() < 1e-9 and np.abs(outputs.dy[-1]).max() > 0.1


def test_exact_outputs_are_the_joints_velocities_and_accelerations_at_every_node(gaits):
    gait = gaits["exact"]
    outputs = NodeOutputs(gait)
    figures = {figure.name: figure for figure in check_self_consistency(gait)}
    assert gait.metrics["output_constraint"] == "exact" and "output_gains" not in gait.metrics
    assert [stage["output_constraint"] for stage in gait.metrics["stages"]] == ["dynamics", "exact"]
    assert max(np.abs(outputs.y).max(), np.abs(outputs.dy).max(), np.abs(outputs.ddy).max() * 1e-2) < 1e-7
    assert figures["output_rates"].passed and "output_dynamics" not in figures
    # nothing is collocated: the joints are the polynomial, the stance sole's pose fixes the floating base
    checked = {figure.name: figure for figure in check_on_model(gait, complete=True)}
    assert {"dynamics_residual", "periodicity", "output_start"} <= set(checked) and "collocation" not in checked
    assert gait.metrics["stance_sole_drift"] < 1e-9


def test_an_edited_velocity_fails_the_exact_outputs(gaits):
    edited = copy.deepcopy(gaits["exact"])
    dq = np.array(edited.trajectory["dq"], dtype=float)
    dq[5, 8] += 1e-3                  # a joint's velocity at a middle node
    edited.trajectory["dq"] = dq
    with pytest.raises(GaitConsistencyError, match="output_rates"):
        check_self_consistency(edited)


def test_output_dynamics_leave_the_transcriptions_drift(gaits):
    gait = gaits["dynamics"]
    figures = {figure.name: figure for figure in check_self_consistency(gait)}
    # 1.0e-2 rad on this 11-node gait, within the family's tolerance
    assert gait.metrics["output_gains"] == {"kp": nlp.DEFAULT_GAINS[0], "kd": nlp.DEFAULT_GAINS[1]}
    assert 1e-3 < gait.metrics["output_error"] < figures["output_error"].tolerance
    assert figures["output_dynamics"].value < 1e-6
    assert {figure.name for figure in check_on_model(gait, complete=True)} >= {"output_dynamics", "collocation"}


def test_an_edited_coefficient_fails_the_imposed_outputs(gaits):
    edited = copy.deepcopy(gaits["position"])
    alpha = np.array(edited.alpha, dtype=float)
    alpha[3, 4] += 1e-4
    edited.alpha = alpha
    with pytest.raises(GaitConsistencyError, match="output_error"):
        check_self_consistency(edited)


def test_an_unknown_way_is_refused():
    with pytest.raises(ValueError, match="output_constraint must be one of"):
        nlp.FlatFootGaitProblem(exoskeleton("sideways"), with_saltation=False)
