"""Closed-loop evaluation: engines, fall detection, push recovery, Poincare map, first passage, CLI.

A real gait is planned once (IPOPT, w1 = 1, w2 = 0, the planner's defaults: a few seconds) and
walked in real MuJoCo and in the exact hybrid model through the node's HzdController.
"""

import math

import numpy as np
import pytest

pytest.importorskip("mujoco")

from hzd_core.evaluation import Perturbation, evaluate_gait  # noqa: E402
from hzd_core.evaluation.engines import HybridEngine, TerrainProfile  # noqa: E402
from hzd_core.evaluation.first_passage import first_passage  # noqa: E402
from hzd_core.evaluation.poincare import ReturnMap, poincare_analysis  # noqa: E402
from hzd_core.planning import PlanRequest, plan_gait  # noqa: E402
from hzd_core.sim.terrain import Terrain, parse_terrain  # noqa: E402


@pytest.fixture(scope="module")
def torque_gait(tmp_path_factory):
    result = plan_gait(PlanRequest(w1=1.0, w2=0.0))
    assert result.success, result.message
    path = result.gait.save(tmp_path_factory.mktemp("gaits") / "amber_w1_1_w2_0.yaml")
    return result.gait, path


def test_mujoco_run_walks_flat_ground_and_records_the_zero_dynamics(torque_gait):
    gait, _ = torque_gait
    result = evaluate_gait(gait, terrain="flat", steps=5, engine="mujoco", safety=False)
    assert result.walked and result.steps == 5 and result.failure == "" and result.time_to_failure is None
    assert math.isfinite(result.torque_squared_per_step) and result.torque_squared_per_step > 0
    for record in result.records[1:]:
        assert record.samples.shape[1] == 2
        assert record.samples[-1, 0] > record.samples[0, 0]     # p_hip advances through the step
        assert abs(record.duration - gait.step_duration) < 0.3 * gait.step_duration


def test_hybrid_engine_under_the_ideal_controller_reproduces_the_planned_orbit(torque_gait):
    gait, _ = torque_gait
    result = evaluate_gait(gait, terrain="flat", steps=3, engine="hybrid", controller="ideal")
    assert result.walked, result.failure
    for record in result.records:
        assert abs(record.duration - gait.step_duration) < 0.02 * gait.step_duration, record.duration
    # post-impact hip velocity, sampled 20 ms after each impact, repeats from step to step (periodic orbit)
    velocities = [r.post_impact[1] for r in result.records]
    assert max(velocities) - min(velocities) < 0.01, velocities


def test_hybrid_engine_keeps_the_stance_foot_pinned_and_swaps_legs_at_impact(torque_gait):
    gait, _ = torque_gait
    engine = HybridEngine(gait, Terrain.flat())
    stance_before = engine.stance
    foot = np.array(engine.model.stance_foot(engine.to_stance_frame(engine.x)[:7])).ravel()
    torque = np.zeros(4)
    for _ in range(50):
        engine.advance(torque)
    moved = np.array(engine.model.stance_foot(engine.to_stance_frame(engine.x)[:7])).ravel()
    np.testing.assert_allclose(moved, foot, atol=1e-6)
    # falling with zero torque: either the swing foot lands (impact, stance swaps) or the model is left
    for _ in range(2000):
        engine.advance(torque)
        if engine.impacts or engine.failure():
            break
    assert engine.impacts >= 1 and engine.stance != stance_before or engine.failure()


@pytest.mark.parametrize("engine", ["mujoco", "hybrid"])
def test_a_high_step_makes_the_gait_fail_with_a_reason(torque_gait, engine):
    gait, _ = torque_gait
    result = evaluate_gait(gait, terrain="step:0.1@0.4", steps=12, engine=engine, safety=False)
    assert not result.walked
    assert result.failure and result.time_to_failure is not None and result.time_to_failure > 0
    assert result.steps < 12


def test_push_raises_the_deviation_which_then_decays(torque_gait):
    gait, _ = torque_gait
    result = evaluate_gait(gait, terrain="flat", steps=10, engine="hybrid",
                           perturbation=Perturbation(at_step=3, base_velocity=(0.2, 0.0, 0.0)))
    assert result.walked, result.failure
    before, after = max(result.deviation[1:4]), max(result.deviation[4:6])
    assert after > 10 * max(before, 1e-4), result.deviation
    assert result.convergence_factor is not None and result.convergence_factor < 1.0
    assert result.deviation[-1] < 0.5 * after


def test_poincare_spectral_radius_predicts_how_a_perturbation_decays(torque_gait):
    gait, _ = torque_gait
    analysis = poincare_analysis(gait, epsilon=1e-5)
    assert analysis.fixed_point_residual < 1e-8
    assert 0.0 < analysis.spectral_radius < 1.0
    dominant = int(np.argmax(np.abs(analysis.eigenvalues)))
    assert abs(analysis.eigenvalues[dominant].imag) < 1e-9, "this gait's slowest mode is real"
    _, vectors = np.linalg.eig(analysis.jacobian)
    direction = np.real(vectors[:, dominant])
    step_map = ReturnMap(gait)
    z = analysis.fixed_point + 1e-4 * direction / np.abs(direction).max()
    for _ in range(3):
        z = step_map(z)
    ratio = np.abs(z - analysis.fixed_point).max() / 1e-4
    assert ratio == pytest.approx(analysis.spectral_radius ** 3, rel=0.05)


def test_first_passage_counts_steps_until_failure(torque_gait):
    gait, _ = torque_gait
    result = first_passage(gait, amplitudes=(0.0, 0.08), seeds=(0,), max_steps=4, engine="hybrid")
    assert result.steps.shape == (2, 1)
    assert result.walked[0, 0] and result.steps[0, 0] == 4
    assert not result.walked[1, 0] and result.steps[1, 0] < 4
    assert result.mean_steps == pytest.approx(result.steps.mean())
    summary = result.summary()
    assert summary["survival_per_amplitude"] == [1.0, 0.0]
    assert 0.0 < summary["amplitude_50"] < 0.08


def test_terrain_profile_agrees_with_the_terrain():
    rng = np.random.default_rng(1)
    for spec in ("flat", "slope:-1", "step:0.02@1", "rough:0.02:4"):
        terrain = parse_terrain(spec)
        profile = TerrainProfile(terrain)
        for x in np.concatenate([rng.uniform(-2.0, 8.0, 200), [0.5, 1.0, 1.0 - 1e-9]]):
            assert profile.height(x) == pytest.approx(terrain.height(x), abs=1e-12), (spec, x)


def test_bad_inputs_are_refused_with_a_clear_message(torque_gait):
    gait, _ = torque_gait
    with pytest.raises(ValueError, match="expected push"):
        Perturbation.parse("shove:1@2")
    with pytest.raises(ValueError, match="unknown engine"):
        evaluate_gait(gait, engine="raisim")
    with pytest.raises(ValueError, match="needs a seed"):
        evaluate_gait(gait, terrain="rough:0.01")
    with pytest.raises(ValueError, match="hybrid engine only"):
        evaluate_gait(gait, engine="mujoco", controller="ideal")


def test_cli_runs_a_gait_file_and_refuses_a_missing_one(torque_gait, tmp_path, capsys):
    from hzd_planner.evaluate_cli import main

    _, path = torque_gait
    out = tmp_path / "runs.json"
    assert main(["run", str(path), "--terrain", "flat", "--steps", "3", "--engine", "hybrid", "--json", str(out)]) == 0
    assert "walked" in capsys.readouterr().out and out.is_file()
    with pytest.raises(SystemExit) as stopped:
        main(["run", str(tmp_path / "missing.yaml")])
    assert stopped.value.code == 2 and "cannot read gait file" in capsys.readouterr().err
    assert main(["run", str(path), "--terrain", "bumpy"]) == 2
    assert "bad terrain spec" in capsys.readouterr().err


def test_atalante_gait_files_run_in_mujoco_and_a_fall_is_the_com_below_0_4_m():
    from hzd_core.atalante.gaits import standing_gait

    gait = standing_gait()          # the exoskeleton's placeholder (time phase, relabels every 0.6 s)
    standing = evaluate_gait(gait, terrain="flat", steps=2)
    assert standing.walked and standing.steps == 2 and standing.records[1].samples.shape[1] == 2
    pushed = evaluate_gait(gait, terrain="flat", steps=8, perturbation="push:1.5@1", max_time=8.0)
    assert not pushed.walked and "COM" in pushed.failure and pushed.time_to_failure < 8.0
    with pytest.raises(ValueError, match="flat ground only"):
        evaluate_gait(gait, terrain="slope:1")
    with pytest.raises(ValueError, match="MuJoCo only"):
        evaluate_gait(gait, engine="hybrid")


def test_atalante_study_plots_time_to_failure_against_torque_per_weighting(tmp_path):
    import dataclasses

    from hzd_core.atalante.gaits import standing_gait
    from hzd_core.atalante.study import run_atalante_study

    files = []
    for i, weights in enumerate(({"w1": 1e-6, "w2": 0.0}, {"w1": 1e-6, "w2": 1e6})):
        gait = dataclasses.replace(standing_gait(), weights=weights)
        files.append(gait.save(tmp_path / "gaits" / f"exo_{i}.yaml"))
    rows = run_atalante_study(files, tmp_path / "out", max_time=1.5)
    assert [(r["w1"], r["w2"]) for r in rows] == [(1e-6, 0.0), (1e-6, 1e6)]
    assert all(r["time_to_failure"] == 1.5 and not r["fell"] for r in rows)   # standing: capped, not fallen
    assert (tmp_path / "out" / "atalante_time_vs_torque.png").stat().st_size > 1000


def test_a_push_during_the_first_step_changes_the_walk(torque_gait):
    gait, _ = torque_gait
    calm = evaluate_gait(gait, steps=2, engine="hybrid")
    pushed = evaluate_gait(gait, steps=2, engine="hybrid", perturbation="push:0.2@0")
    assert pushed.perturbation == "push:0.2:0:0@0"
    assert abs(pushed.records[1].post_impact[1] - calm.records[1].post_impact[1]) > 0.01


def test_study_gait_planning_resumes_from_the_files_it_finds(tmp_path):
    """Existing gait files are kept (no solve); the command says how many gaits the folder holds."""
    import dataclasses

    from hzd_core.atalante.gaits import standing_gait
    from hzd_core.atalante.study import STUDY_WEIGHTS, plan_study_gaits, study_gait_name
    from hzd_planner.evaluate_cli import main

    for w1, w2 in STUDY_WEIGHTS:
        dataclasses.replace(standing_gait(), weights={"w1": w1, "w2": w2}).save(
            tmp_path / study_gait_name(0, w1, w2))
    records = plan_study_gaits(tmp_path, count=1, seed=3)
    assert [(r["w1"], r["w2"], r["status"]) for r in records] == [(w1, w2, "kept") for w1, w2 in STUDY_WEIGHTS]
    assert (tmp_path / "planning.json").is_file()
    assert main(["atalante-gaits", "--subjects", "1", "--out", str(tmp_path)]) == 0
    assert main(["atalante-gaits", "--subjects", "1", "--out", str(tmp_path), "--weights", "1e-6"]) == 2


def test_recorded_command_writes_a_whole_folder_of_gaits_as_a_glob(tmp_path):
    from hzd_planner.evaluate_cli import _command_line

    files = [tmp_path / f"g{i}.yaml" for i in range(3)]
    for path in files:
        path.write_text("robot: atalante\n")
    files = [str(path) for path in files]
    expected = f"hzd-evaluate atalante-study {tmp_path}/*.yaml --out o"
    assert _command_line(["atalante-study", *files, "--out", "o"]) == expected
    # not every file of the folder: the files stay listed
    assert _command_line(["atalante-study", *files[:2]]) == f"hzd-evaluate atalante-study {files[0]} {files[1]}"
