"""The reality-gap evaluation (``hzd_core.evaluation.gap``, ``hzd-evaluate gap``).

Uses the committed gait files of the study (docs/results/gaits), so no planning is needed; every
closed-loop run here is a few steps of MuJoCo (well under a second each).
"""

import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from support import committed_file

pytest.importorskip("mujoco")

from hzd_core.evaluation import evaluate_gait  # noqa: E402
from hzd_core.evaluation.engines import MujocoEngine  # noqa: E402
from hzd_core.evaluation.gap import (  # noqa: E402
    AXES,
    COMBINED,
    GapConfig,
    GapEngine,
    Mismatch,
    axis_mismatch,
    evaluate_gap,
    plan_jobs,
    return_map_slope,
    run_key,
    wilson_interval,
)
from hzd_core.evaluation.gap_study import run_gap_study  # noqa: E402
from hzd_core.gait import Gait  # noqa: E402
from hzd_core.sim.terrain import Terrain  # noqa: E402

GAITS = Path(__file__).resolve().parents[3] / "docs" / "results" / "gaits"
TORQUE_GAIT = GAITS / "amber3m_w1_1_w2_0.yaml"
BALANCED_GAIT = GAITS / "amber3m_w1_1_w2_1.yaml"


@pytest.fixture(scope="module")
def gait():
    return Gait.load(committed_file(TORQUE_GAIT))


def _same_run(a, b):
    left, right = a.summary(), b.summary()
    left.pop("wall_time"), right.pop("wall_time")
    assert left == right
    assert len(a.records) == len(b.records)
    for x, y in zip(a.records, b.records, strict=True):
        assert x.duration == y.duration and x.torque_squared == y.torque_squared
        assert np.array_equal(x.samples, y.samples)


def test_zero_mismatch_reproduces_the_nominal_evaluation_exactly(gait):
    nominal = evaluate_gait(gait, terrain="flat", steps=4, engine="mujoco", safety=False)
    assert nominal.walked
    _same_run(nominal, evaluate_gap(gait, Mismatch(), seed=7, steps=4))
    _same_run(nominal, evaluate_gap(gait, "none", seed=0, steps=4))
    # the wrapper itself, forced in with nothing to change, is transparent too
    forced = evaluate_gait(gait, terrain="flat", steps=4, engine="mujoco", safety=False,
                           engine_wrapper=lambda engine: GapEngine(engine, Mismatch(), 3))
    _same_run(nominal, forced)


def test_the_same_seed_gives_the_same_run_and_another_seed_another(gait):
    mismatch = COMBINED[2.0]
    first = evaluate_gap(gait, mismatch, seed=3, steps=3)
    again = evaluate_gap(gait, mismatch, seed=3, steps=3)
    other = evaluate_gap(gait, mismatch, seed=4, steps=3)
    _same_run(first, again)
    assert first.summary()["torque_squared_per_step"] != other.summary()["torque_squared_per_step"]
    assert not np.array_equal(first.records[-1].samples, other.records[-1].samples)


def test_a_seed_is_one_robot_further_off_at_a_larger_level(gait):
    def masses(level, seed):
        engine = GapEngine(MujocoEngine(gait, Terrain.flat()), Mismatch(inertial=level), seed)
        return engine.mjmodel.body_mass[1:].copy()

    nominal = MujocoEngine(gait, Terrain.flat()).sim.model.body_mass[1:].copy()
    small, large = masses(0.1, 5) / nominal - 1.0, masses(0.3, 5) / nominal - 1.0
    assert np.allclose(large, 3.0 * small)                  # common random numbers
    assert np.all(np.abs(small) <= 0.1 + 1e-12) and np.any(np.abs(small) > 0.01)
    assert not np.allclose(masses(0.1, 6) / nominal - 1.0, small)
    # the nominal engine's model is a fresh compile each time: nothing leaks between runs
    assert np.array_equal(MujocoEngine(gait, Terrain.flat()).sim.model.body_mass[1:], nominal)


def test_torque_friction_and_sensing_change_what_they_should(gait):
    engine = GapEngine(MujocoEngine(gait, Terrain.flat()),
                       Mismatch(torque_scale=0.2, friction=2.0, quantisation=100.0, velocity_noise=0.1), 1)
    model = engine.mjmodel
    assert np.all(np.abs(model.actuator_gear[:, 0] - 1.0) <= 0.2) and np.any(model.actuator_gear[:, 0] != 1.0)
    dofs = [int(model.jnt_dofadr[model.actuator_trnid[a, 0]]) for a in range(model.nu)]
    assert np.all(model.dof_frictionloss[dofs] > 0) and np.all(model.dof_frictionloss[dofs] <= 2.0)
    assert np.all(model.dof_frictionloss[:3] == 0)           # the boom's joints are not touched
    q_true, dq_true, _ = engine.inner.state()
    q, dq, _ = engine.state()
    quanta = engine._quanta
    assert np.allclose(np.round(q[2:] / quanta) * quanta, q[2:]) and np.all(np.abs(q[2:] - q_true[2:]) <= quanta / 2)
    assert np.array_equal(q[:2], q_true[:2]) and np.array_equal(dq[:2], dq_true[:2])
    assert not np.array_equal(dq[2:], dq_true[2:])


def test_the_delay_line_and_the_first_order_lag_act_at_the_physics_step(gait):
    a, b, c = np.full(4, 1.0), np.full(4, 2.0), np.full(4, 3.0)
    delayed = GapEngine(MujocoEngine(gait, Terrain.flat()), Mismatch(delay=0.001), 0)
    assert delayed.inner.substeps == 2 and delayed.realised["delay_steps"] == 2
    delayed.advance(a)
    assert np.array_equal(delayed.applied, a)                # the line starts full of the first command
    delayed.advance(b)
    assert np.array_equal(delayed.applied, a)                # one 1 ms tick later ...
    delayed.advance(c)
    assert np.array_equal(delayed.applied, b)                # ... the actuators see the previous command
    lagged = GapEngine(MujocoEngine(gait, Terrain.flat()), Mismatch(lag=0.004), 0)
    lagged.advance(np.zeros(4))
    lagged.advance(np.ones(4))
    dt = lagged.mjmodel.opt.timestep
    assert np.allclose(lagged.applied, 1.0 - math.exp(-2 * dt / 0.004))


def test_mismatch_specs_parse_and_bad_ones_are_refused():
    mismatch = Mismatch.parse("inertial=0.2,delay=0.002")
    assert mismatch == Mismatch(inertial=0.2, delay=0.002) and Mismatch.parse(mismatch.spec) == mismatch
    assert Mismatch.parse("none").is_zero and Mismatch().spec == "none"
    assert not Mismatch(delay=0.01).random and Mismatch(friction=1.0).random
    for bad in ("mass=0.1", "delay", "delay=x", "delay=-1", "inertial=1.5"):
        with pytest.raises(ValueError):
            Mismatch.parse(bad)
    with pytest.raises(ValueError):
        axis_mismatch("wind", 1.0)
    assert axis_mismatch("combined", 3.0) == COMBINED[3.0] and axis_mismatch("lag", 0.01) == Mismatch(lag=0.01)


def test_wilson_interval_and_the_fitted_slope():
    low, high = wilson_interval(5, 10)
    assert math.isclose(low, 0.2366, abs_tol=1e-3) and math.isclose(high, 0.7634, abs_tol=1e-3)
    assert wilson_interval(0, 10)[0] == 0.0 and math.isclose(wilson_interval(0, 10)[1], 0.2775, abs_tol=1e-3)
    assert wilson_interval(0, 0) == (0.0, 1.0)

    class Record:
        def __init__(self, v):
            self.post_impact = (0.0, v)

    class Result:
        pass

    result = Result()
    result.records = [Record(9.0)] + [Record(0.5 + 0.1 * 0.6 ** k) for k in range(10)]   # first step skipped
    assert math.isclose(return_map_slope(result), 0.6, rel_tol=1e-9)
    result.records = result.records[:4]
    assert return_map_slope(result) is None


def test_jobs_put_seeds_outermost_and_run_deterministic_axes_once():
    config = GapConfig(gaits=("a.yaml", "b.yaml"), axes=("delay", "friction"), seeds=3, steps=5)
    jobs = plan_jobs(config)
    delays, frictions = len(AXES["delay"][0]), len(AXES["friction"][0])
    assert len(jobs) == 2 * (1 + delays + frictions) + 2 * 2 * frictions
    seeds = [args[3] for _, args in jobs]
    assert seeds == sorted(seeds)
    assert len({key for key, _ in jobs}) == len(jobs)


def test_the_study_writes_its_report_and_resumes(gait, tmp_path):
    committed_file(BALANCED_GAIT)
    logs = []
    config = GapConfig(gaits=(str(TORQUE_GAIT), str(BALANCED_GAIT)), axes=("quantisation",), seeds=2, steps=2,
                       poincare=False, command="hzd-evaluate gap ...")
    report = run_gap_study(tmp_path, config, log=logs.append)
    for name in ("gap.json", "gap.md", "gap_runs.jsonl", "gap_survival.png", "gap_steps.png", "gap_predictors.png"):
        assert (tmp_path / name).is_file(), name
    runs = (tmp_path / "gap_runs.jsonl").read_text().splitlines()
    assert len(runs) == 2 * (1 + len(AXES["quantisation"][0]))
    assert json.loads((tmp_path / "gap.json").read_text())["gaits"][0]["nominal"]["walked"]
    assert {g["label"] for g in report["gaits"]} == {"(1, 0)", "(1, 1)"}
    assert "quantisation" in (tmp_path / "gap.md").read_text()
    logs.clear()
    run_gap_study(tmp_path, config, log=logs.append)          # everything cached: nothing runs again
    assert any("0 to run" in line for line in logs)
    assert len((tmp_path / "gap_runs.jsonl").read_text().splitlines()) == len(runs)


def test_cli_single_run_and_bad_arguments(gait, tmp_path, capsys):
    from hzd_planner.evaluate_cli import main

    out = tmp_path / "one.json"
    assert main(["gap", str(TORQUE_GAIT), "--mismatch", "delay=0.002", "--steps", "2", "--json", str(out)]) == 0
    summary = json.loads(out.read_text())[0]
    assert summary["walked"] and summary["mismatch"] == "delay=0.002"
    assert main(["gap", str(TORQUE_GAIT), "--mismatch", "mass=2"]) == 2
    assert main(["gap", str(TORQUE_GAIT), "--axes", "wind", "--out", str(tmp_path)]) == 2
    for bad in ("wind=1", "friction=a", "friction", "combined=9"):
        assert main(["gap", str(TORQUE_GAIT), "--axes", "combined", "--levels", bad, "--out", str(tmp_path)]) == 2
    with pytest.raises(SystemExit):
        main(["gap", str(tmp_path / "missing.yaml"), "--mismatch", "none"])
    capsys.readouterr()


# ---------------------------------------------------------------------- the shared runner, Ray, the network in combined
def _cell_square(x):
    if x < 0:
        raise ValueError("negative")
    return x * x


def test_run_cells_reports_every_cell_as_it_finishes_and_routes_failures():
    from hzd_core.evaluation.parallel import run_cells

    cells = [(f"c{x}", {"x": x}) for x in (1, -1, 3)]
    for workers in (1, 2):
        results, failures = {}, {}

        def failed(key, error, failures=failures):
            failures[key] = str(error)

        assert run_cells(_cell_square, cells, results.__setitem__, workers=workers, failed=failed) == 3
        assert results == {"c1": 1, "c3": 9} and failures == {"c-1": "negative"}
    with pytest.raises(ValueError, match="negative"):        # no failure callback: the error propagates
        run_cells(_cell_square, cells, lambda *_: None)
    assert run_cells(_cell_square, [], lambda *_: None) == 0


def _study_runs(path):
    runs = {}
    for line in (path / "gap_runs.jsonl").read_text().splitlines():
        record = json.loads(line)
        record.pop("wall_time")
        runs[record["key"]] = record
    return runs


def test_the_study_on_a_local_ray_cluster_equals_the_process_pool_run(gait, tmp_path, monkeypatch):
    pytest.importorskip("ray")
    monkeypatch.setenv("RAY_USAGE_STATS_ENABLED", "0")
    config = GapConfig(gaits=(str(TORQUE_GAIT),), axes=("friction", "combined"), seeds=2, steps=2, poincare=False,
                       levels={"friction": (5.0,), "combined": (2.0,)}, workers=2)
    run_gap_study(tmp_path / "processes", config, log=lambda *_: None)
    ray_config = replace(config, workers=1, ray_address="local")
    report = run_gap_study(tmp_path / "ray", ray_config, log=lambda *_: None)
    processes, ray_runs = _study_runs(tmp_path / "processes"), _study_runs(tmp_path / "ray")
    assert len(processes) == 1 + 2 * 2 and processes == ray_runs      # every run identical, whichever runner
    assert "Ray local" not in (tmp_path / "processes" / "gap.md").read_text()
    assert report["gaits"][0]["cells"]["combined/2"]["n"] == 2


def test_the_combined_severities_include_the_network_and_run_through_the_protocol(gait):
    for severity, mismatch in COMBINED.items():
        assert mismatch.network and mismatch.loss > 0 and mismatch.jitter > 0, severity
    losses = [COMBINED[s].loss for s in sorted(COMBINED)]
    jitters = [COMBINED[s].jitter for s in sorted(COMBINED)]
    assert losses == sorted(losses) and jitters == sorted(jitters) and max(jitters) <= 0.004
    run = evaluate_gap(gait, COMBINED[1.0], seed=2, steps=2)
    assert run.network is not None and run.network["state_channel"]["sent"] > 0
    # a combined run's cache key names its severity's mismatch: runs cached before the network was added
    # to the severities are not taken for the new ones
    config = GapConfig(gaits=("a.yaml",))
    assert run_key("a.yaml", "combined", 1.0, 0, config).endswith(COMBINED[1.0].spec)
    assert "jitter=0.001" in run_key("a.yaml", "combined", 1.0, 0, config)
    assert "|" + COMBINED[1.0].spec not in run_key("a.yaml", "friction", 2.0, 0, config)
    with pytest.raises(ValueError, match="severity"):
        axis_mismatch("combined", 9.0)


ATALANTE_GAITS = GAITS.parent / "atalante" / "gaits"


def test_an_atalante_study_pools_the_wearers_per_weighting(tmp_path):
    files = [committed_file(ATALANTE_GAITS / f"atalante_subject{i}_w1_{w}.yaml")
             for w in ("1_w2_0.001", "1e-06_w2_0") for i in (0, 1)]
    config = GapConfig(gaits=tuple(map(str, files)), axes=("inertial", "delay"), seeds=2, max_time=1.0,
                       stale_timeout=0.05, levels={"inertial": (0.2,), "delay": (0.002,)}, poincare=False)
    report = run_gap_study(tmp_path, config, log=lambda *_: None)
    assert [g["name"] for g in report["groups"]] == ["balanced (1, 1e-3)", "torque only (1e-6, 0)"]
    for group in report["groups"]:
        assert group["wearers"] == ["subject0", "subject1"] and group["nominal"]["n"] == 2
        assert group["cells"]["inertial/0.2"]["n"] == 2 * 2 and group["cells"]["delay/0.002"]["n"] == 2
        assert group["nominal"]["walked"] == 2            # 1 s: no wearer's gait falls that early
    runs = _study_runs(tmp_path)
    assert all("|time 1|stale 0.05" in key for key in runs) and len(runs) == 4 * (1 + 1 + 2)
    comparison = report["comparisons"][0]
    assert comparison["per_axis"]["inertial"] is not None
    assert comparison["paired"]["pairs"] == 2 * 2 + 2 and comparison["paired_per_axis"]["delay"]["pairs"] == 2
    assert comparison["wearers_both_walk_nominally"] == ["subject0", "subject1"]
    assert comparison["both_walk_nominally"]["first"]["n"] == 2 * 2 + 2
    text = (tmp_path / "gap.md").read_text()
    assert "pooled per weighting" in text and "Fisher" in text and "McNemar" in text
    assert (tmp_path / "gap_survival.png").stat().st_size > 1000 and (tmp_path / "gap_steps.png").is_file()
    with pytest.raises(ValueError, match="one robot"):
        run_gap_study(tmp_path, replace(config, gaits=(str(files[0]), str(TORQUE_GAIT))), log=lambda *_: None)


def test_pooled_counts_fisher_and_the_paired_test():
    from hzd_core.evaluation.gap_groups import fisher, paired, pooled

    def run(wearer, seed, walked, steps=10):
        return {"wearer": wearer, "axis": "inertial", "level": 0.2, "seed": seed, "walked": walked, "steps": steps,
                "time_to_failure": None if walked else 3.0, "failure": None if walked else "fell: COM 0.3 m"}

    a = [run("s0", k, True) for k in range(10)]
    b = [run("s0", k, k < 2, 4) for k in range(10)]
    cell = pooled(b)
    assert (cell["n"], cell["walked"], cell["median_time_to_failure"]) == (10, 2, 3.0)
    assert cell["failure_counts"] == {"fell": 8} and cell["wilson_low"] < 0.2 < cell["wilson_high"]
    assert fisher(pooled(a), cell) < 0.001 and fisher(cell, None) is None
    test = paired(a, b)
    assert (test["pairs"], test["only_first_walked"], test["only_second_walked"]) == (10, 8, 0)
    assert test["p"] == pytest.approx(2 * 0.5 ** 8, rel=1e-3) and paired(a, a)["p"] == 1.0 and paired(a, []) is None
