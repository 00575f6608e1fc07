"""The AMBER gait library: a request between its weightings reaches the continuation's optimum from
the entries on either side, in fewer iterations; the better of the two starts is kept; the shipped file fits
the NLP; a missing, damaged, switched-off or other robot's file, a torque-only request and a request with step
targets go the continuation's way and say why."""

from __future__ import annotations

import io
import json
import logging
import math

import numpy as np
import pytest

from hzd_core.atalante import library as atalante_library
from hzd_core.planar import library as amber_library
from hzd_core.planar.gait import gait_problem
from hzd_core.planar.metrics import DEFAULT_NUM_NODES
from hzd_core.planar.model import planar_model
from hzd_core.planning import PlanRequest, plan_gait
from hzd_core.trajopt import gait_library as shared
from hzd_core.trajopt.solve import CONVERGED_STATUSES

DEFAULTS = dict(amber_library.DEFAULT_TARGETS)


@pytest.fixture(scope="module")
def problem():
    return gait_problem(planar_model("amber3m"), num_intervals=(DEFAULT_NUM_NODES - 1) // 2)


def _plan(monkeypatch, setting, progress=None, **request):
    if setting is None:
        monkeypatch.delenv(amber_library.ENVIRONMENT_VARIABLE, raising=False)
    else:
        monkeypatch.setenv(amber_library.ENVIRONMENT_VARIABLE, str(setting))
    result = plan_gait(PlanRequest(robot="amber3m", **request), progress=progress)
    assert result.success, result.message
    return result


def test_the_shipped_library_fits_the_nlp_and_covers_the_weightings(problem):
    path = amber_library.library_file("amber3m")
    shipped = shared.GaitLibrary.load(path)
    assert shipped.robot == "amber3m" and path.stat().st_size < 500_000      # 43 gaits: 0.39 MB
    assert shipped.signatures["full"] == shared.signature(problem), (
        "the AMBER gait library is for another NLP layout: python -m hzd_core.planar.library build")
    weights = [(entry.w1, entry.w2) for entry in shipped.entries]
    assert weights == [(pytest.approx(w1), pytest.approx(w2)) for w1, w2 in amber_library.default_weights()]
    assert all(entry.kappa > 0 and entry.targets == DEFAULTS for entry in shipped.entries)
    # neighbouring entries are at most a tenth of a decade apart: every weighting is near one
    coordinates = sorted(shared.weight_coordinate(entry.w1, entry.w2) for entry in shipped.entries[1:-1])
    assert max(np.diff(coordinates)) == pytest.approx(1 / amber_library.STEPS_PER_DECADE)


@pytest.mark.parametrize("weights", [(1.0, 0.27), (0.6, 1.0), (1.0, 0.004)])
def test_a_weighting_between_entries_reaches_the_continuations_optimum_in_fewer_iterations(weights, monkeypatch):
    w1, w2 = weights
    warm = _plan(monkeypatch, None, w1=w1, w2=w2)
    cold = _plan(monkeypatch, "off", w1=w1, w2=w2)
    assert warm.metrics["initial_point"].startswith("library entries ("), warm.metrics["initial_point"]
    assert cold.metrics["initial_point"].startswith("torque-only gait (continuation; the gait library is off")
    assert warm.metrics["objective"] == pytest.approx(cold.metrics["objective"], rel=1e-6)
    np.testing.assert_allclose(warm.gait.trajectory["q"], cold.gait.trajectory["q"], atol=1e-4)
    assert warm.iterations < cold.iterations
    stages = warm.metrics["stages"]
    assert len(stages) == 2 and warm.iterations == sum(stage["iterations"] for stage in stages)


def test_the_lower_of_the_two_starts_is_kept(monkeypatch):
    """Near w2 / w1 = 0.35 the two sides' gaits lead to different local optima: the kept one is the lower."""
    result = _plan(monkeypatch, None, w1=1.0, w2=0.345)
    stages = result.metrics["stages"]
    assert len(stages) == 2 and all(stage["status"] in CONVERGED_STATUSES for stage in stages)
    low, high = sorted(stage["objective"] for stage in stages)
    assert high - low > 1e-3 * low, "the two starts reached one optimum: this test no longer tests the choice"
    assert result.metrics["objective"] == low
    kept = min(stages, key=lambda stage: stage["objective"])["start"]
    assert result.metrics["initial_point"].endswith(f"kept the gait from {kept}")
    continuation = _plan(monkeypatch, "off", w1=1.0, w2=0.345)
    assert low <= continuation.metrics["objective"] * (1 + 1e-9)


@pytest.mark.parametrize("scale", [1.0, 2.0, 100.0])
def test_a_weighting_of_the_library_starts_from_its_own_entry_at_any_scale(scale, monkeypatch):
    """(c, c) is the (1, 1) entry's problem with c times its objective: the entry's multipliers scaled by c."""
    result = _plan(monkeypatch, None, w1=scale, w2=scale)
    unit = _plan(monkeypatch, None, w1=1.0, w2=1.0)
    assert result.metrics["initial_point"] == "library entry (1, 1)" and len(result.metrics["stages"]) == 1
    # a bound, not one count: the count is the iteration path's (unscaled multipliers: 9; the continuation: 48)
    assert max(result.iterations, unit.iterations) <= 6
    assert result.metrics["objective"] == pytest.approx(scale * unit.metrics["objective"], rel=1e-9)


def test_the_progress_of_two_starts_counts_on(monkeypatch):
    reports = []
    result = _plan(monkeypatch, None, w1=1.0, w2=0.3, progress=lambda i, f, inf, t: reports.append((i, t)))
    iterations = [i for i, _ in reports]
    assert len(result.metrics["stages"]) == 2 and iterations == list(range(len(iterations)))
    assert iterations[-1] == result.iterations + 1          # two runs, each reporting its iterations 0..n
    assert all(b[1] >= a[1] for a, b in zip(reports, reports[1:], strict=False))


def test_a_spent_time_limit_stops_further_starts(planner_clock, monkeypatch):
    """The stepped clock spends the limit in the first start's first iteration, on any machine."""
    monkeypatch.delenv(amber_library.ENVIRONMENT_VARIABLE, raising=False)
    late = plan_gait(PlanRequest(robot="amber3m", w1=1.0, w2=0.3, time_limit=10.0))
    assert not late.success and late.status == "Maximum_WallTime_Exceeded"
    assert [stage["status"] for stage in late.metrics["stages"]] == ["Maximum_WallTime_Exceeded"], (
        "neither the second start nor the continuation runs once the time is spent")
    assert late.metrics["initial_point"].endswith("(time limit reached)")


def test_either_side_picks_the_neighbours_in_the_weighting(problem):
    empty = np.zeros(1)

    def entry(w1, w2):
        return shared.LibraryEntry("full", None, w1, w2, DEFAULTS, 1.0, 1, empty, empty, empty, kappa=1.0)

    shelf = shared.GaitLibrary({"full": shared.signature(problem)}, [entry(1.0, 0.0), entry(1.0, 0.1),
                                                                      entry(1.0, 1.0), entry(0.0, 1.0)],
                               robot="amber3m")

    def sides(w1, w2, targets=DEFAULTS):
        entries, reason = shelf.either_side(problem, w1, w2, targets)
        return [(e.w1, e.w2) for e in entries] if entries else reason

    assert sides(1.0, 0.5) == [(1.0, 1.0), (1.0, 0.1)]       # below and above in log10(w1 / w2)
    assert sides(3.0, 3.0) == [(1.0, 1.0)]                    # at an entry's ratio: that entry alone
    assert sides(1.0, 1e-3) == [(1.0, 0.1), (1.0, 0.0)]      # the torque-only gait bounds the small ratios
    assert sides(1e-3, 1.0) == [(0.0, 1.0), (1.0, 1.0)]
    assert sides(0.0, 5.0) == [(0.0, 1.0)]
    assert sides(3.0, 0.3) == [(1.0, 0.1)]                    # log10(3 / 0.3) = 1.0000000000000002: the same
    del shelf.entries[-1]                                      # without the (0, 1) end: the last entry alone
    assert sides(1e-3, 1.0) == [(1.0, 1.0)]
    assert "no entry" in sides(1.0, 0.5, dict(DEFAULTS, step_duration=0.5))
    shelf.signatures["full"] = dict(shelf.signatures["full"], num_nodes=99)
    assert "another NLP layout" in sides(1.0, 0.5) and "planar.library build" in sides(1.0, 0.5)


def test_a_torque_only_request_starts_from_the_torque_only_entry(monkeypatch):
    torque = _plan(monkeypatch, None, w1=1.0, w2=0.0)
    reference = _plan(monkeypatch, "off", w1=1.0, w2=0.0)       # IPOPT from the reference guess
    assert torque.metrics["initial_point"] == "library entry (1, 0)"
    assert torque.metrics["objective"] == pytest.approx(reference.metrics["objective"], rel=1e-6)
    assert torque.iterations < reference.iterations


def test_a_request_the_library_does_not_fit_goes_the_continuations_way(monkeypatch):
    targeted = _plan(monkeypatch, None, w1=1.0, w2=1.0, step_duration=0.45)
    assert "no entry for these step targets" in targeted.metrics["initial_point"]
    assert targeted.gait.step_duration == pytest.approx(0.45)


def _rewritten(data: bytes, damage: str) -> bytes:
    """The library ``data`` with one field or array made invalid."""
    arrays = dict(np.load(io.BytesIO(data)))
    header = json.loads(arrays["header"].tobytes())
    if damage == "extra_rows":
        arrays["full_lam_x"] = np.vstack([arrays["full_lam_x"], arrays["full_lam_x"][:1]])
    elif damage == "zero_target":
        header["entries"][3]["targets"]["step_duration"] = 0.0
    elif damage == "infinite_ratio":
        header["entries"][5].update(w1=1e308, w2=1e-308)
    arrays["header"] = np.frombuffer(json.dumps(header).encode(), dtype=np.uint8)
    buffer = io.BytesIO()
    np.savez_compressed(buffer, **arrays)
    return buffer.getvalue()


EXPECTED = {"missing": "cannot be read", "garbage": "damaged", "truncated": "damaged",
            "atalante": "is a library of atalante gaits, not of amber3m's",
            "extra_rows": "full_lam_x: 44 rows for 43 entries", "zero_target": "'step_duration' = 0.0 is zero",
            "infinite_ratio": "entry weights (1e+308, 1e-308) do not fit"}


@pytest.mark.parametrize("damage", list(EXPECTED))
def test_a_missing_damaged_or_other_robots_library_is_not_used_and_says_why(damage, tmp_path, monkeypatch, caplog):
    path = tmp_path / "library.npz"
    shipped = amber_library.library_file("amber3m").read_bytes()
    if damage == "garbage":
        path.write_bytes(b"\x00not a library" * 99)
    elif damage == "truncated":
        path.write_bytes(shipped[: len(shipped) // 3])
    elif damage == "atalante":
        path.write_bytes(atalante_library.LIBRARY_FILE.read_bytes())
    elif damage != "missing":
        path.write_bytes(_rewritten(shipped, damage))
    expected = EXPECTED[damage]
    with caplog.at_level(logging.INFO, logger=amber_library.__name__):
        result = _plan(monkeypatch, path, w1=1.0, w2=0.6)
    assert expected in result.metrics["initial_point"], result.metrics["initial_point"]
    assert result.metrics["initial_point"].startswith("torque-only gait (continuation")
    warnings = [record for record in caplog.records if record.levelno == logging.WARNING]
    assert warnings and expected in warnings[0].getMessage()


def test_a_built_library_is_read_back_with_its_entries_and_serves_a_request(tmp_path, monkeypatch):
    path = tmp_path / "amber.npz"
    built = amber_library.build_library(path, weights=[(1.0, 0.0), (1.0, 1.0)], verbose=False)
    loaded = amber_library.load_library("amber3m", path)
    assert [(entry.w1, entry.w2) for entry in loaded.entries] == [(1.0, 0.0), (1.0, 1.0)]
    for ours, theirs in zip(loaded.entries, built.entries, strict=True):
        np.testing.assert_array_equal(ours.x, theirs.x.astype(np.float32))
        assert ours.kappa == theirs.kappa and math.isfinite(ours.objective)
    result = _plan(monkeypatch, path, w1=1.0, w2=0.8)
    assert result.metrics["initial_point"].startswith("library entries (1, 1) and (1, 0)")
