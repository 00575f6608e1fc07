"""Speed libraries: the exact (float64) format, gaits from stored solutions without a solve, the exoskeleton's
library per wearer, and the older float32 files (polished at load)."""

from __future__ import annotations

import shutil
from dataclasses import replace

import numpy as np
import pytest

from hzd_core.flat_foot import gait as flat_foot_gait
from hzd_core.flat_foot.gait import FlatFootGaitProblem
from hzd_core.gait_blend import SpeedGaitError, SpeedGaits, gait_speed, interpolate_gaits
from hzd_core.gait_consistency import output_error
from hzd_core.gait_model_check import check_on_model
from hzd_core.planar.gait import PlanarGaitProblem
from hzd_core.trajopt import speed_library
from hzd_core.trajopt.gait_library import GaitLibrary, LibraryEntry, LibraryError

WEARER = {"height": 1.75, "mass": 70.0}


def _entry(x, lam_x, lam_g, speed=0.5) -> LibraryEntry:
    return LibraryEntry(kind="full", subject=None, w1=1.0, w2=1.0,
                        targets={"step_duration": None, "step_length": None, "speed": speed}, objective=1.0,
                        iterations=3, x=x, lam_x=lam_x, lam_g=lam_g, kappa=1.2345678901234567)


def _signature(variables: int, constraints: int) -> dict:
    return {"full": {"variables": variables, "constraints": constraints}}


def test_an_exact_library_keeps_its_decision_vectors_bit_for_bit_and_its_multipliers_in_float32(tmp_path):
    rng = np.random.default_rng(7)
    x, lam_x, lam_g = rng.normal(size=5) / 3, rng.normal(size=5) / 3, rng.normal(size=4) / 3
    library = GaitLibrary(_signature(5, 4), [_entry(x, lam_x, lam_g)], robot="amber3m", exact=True)
    back = GaitLibrary.load(library.save(tmp_path / "exact.npz"))
    assert back.exact
    (entry,) = back.entries
    np.testing.assert_array_equal(entry.x, x)                        # float64: the solver's own numbers
    np.testing.assert_array_equal(entry.lam_x, lam_x.astype(np.float32))
    assert not np.array_equal(entry.lam_x, lam_x)                    # ... and the multipliers were rounded
    assert entry.kappa == 1.2345678901234567


def test_a_float32_library_reads_back_as_not_exact_and_float64_multipliers_are_refused(tmp_path):
    x = np.linspace(0.1, 0.5, 5)
    rounded = GaitLibrary(_signature(5, 4), [_entry(x, x, x[:4])], robot="amber3m")
    back = GaitLibrary.load(rounded.save(tmp_path / "rounded.npz"))
    assert not back.exact
    np.testing.assert_array_equal(back.entries[0].x, x.astype(np.float32))
    arrays = dict(np.load(tmp_path / "rounded.npz"))
    arrays["full_lam_x"] = arrays["full_lam_x"].astype(np.float64)
    np.savez(tmp_path / "wide_multipliers.npz", **arrays)
    with pytest.raises(LibraryError, match="full_lam_x missing or not float32"):
        GaitLibrary.load(tmp_path / "wide_multipliers.npz")


def test_the_packaged_amber_library_is_exact_and_loads_without_a_solve(monkeypatch):
    assert GaitLibrary.load(speed_library.library_file("amber3m")).exact
    gaits = _without_ipopt(monkeypatch, PlanarGaitProblem, lambda: speed_library.load_speed_gaits("amber3m"))
    assert [round(gait_speed(gait), 3) for gait in gaits] == [round(0.35 + 0.05 * k, 3) for k in range(13)]
    for gait in gaits:
        assert gait.metrics["solver_status"] == speed_library.STORED_STATUS
        check_on_model(gait, complete=True)


def test_the_packaged_rabbit_library_is_one_family_of_checked_gaits_without_a_solve(monkeypatch):
    assert GaitLibrary.load(speed_library.library_file("rabbit")).exact
    gaits = _without_ipopt(monkeypatch, PlanarGaitProblem, lambda: speed_library.load_speed_gaits("rabbit"))
    table = SpeedGaits.from_gaits(gaits)
    assert table.low <= 0.4 and table.high >= 1.1 and len(table.speeds) >= 15, table.speeds
    for gait in gaits:
        assert gait.robot == "rabbit" and gait.metrics["solver_status"] == speed_library.STORED_STATUS
        check_on_model(gait, complete=True)
    for slow, fast in zip(table.speeds, table.speeds[1:], strict=False):       # every blend passes its checks
        table.gait_for((slow + fast) / 2)


def test_a_float32_copy_of_a_library_is_polished_to_the_same_gaits(tmp_path):
    exact = GaitLibrary.load(speed_library.library_file("amber3m"))
    few = GaitLibrary(exact.signatures, exact.entries[3:5], exact.built, robot="amber3m")    # float32
    path = few.save(tmp_path / "float32.npz")
    polished = speed_library.load_speed_gaits("amber3m", path)
    stored = speed_library.load_speed_gaits("amber3m")[3:5]
    assert [gait_speed(g) for g in polished] == [gait_speed(g) for g in stored]
    for a, b in zip(polished, stored, strict=True):
        assert a.metrics["solver_status"] != speed_library.STORED_STATUS      # solved again
        np.testing.assert_allclose(a.alpha, b.alpha, atol=1e-6)


def test_a_stored_solution_moved_off_its_constraints_is_refused(tmp_path):
    exact = GaitLibrary.load(speed_library.library_file("amber3m"))
    entry = exact.entries[4]
    x = entry.x.copy()
    x[10] += 1e-4                    # one coordinate of one node: the dynamics and collocation rows notice
    moved = GaitLibrary(exact.signatures, [replace(entry, x=x)], exact.built, robot="amber3m", exact=True)
    with pytest.raises(LibraryError, match=r"the 0.55 m/s entry is not a checked gait: .*violated"):
        speed_library.load_speed_gaits("amber3m", moved.save(tmp_path / "moved.npz"))


# ---------------------------------------------------------------------- the exoskeleton
def test_the_exoskeleton_library_is_a_speed_grid_at_the_default_step_duration():
    speeds = speed_library.default_speeds("atalante")
    assert speeds == [round(0.075 + 0.025 * k, 6) for k in range(14)]
    for speed in speeds:                 # a speed is a step length over 0.8 s, within the NLP's ranges
        length = speed * flat_foot_gait.DEFAULT_STEP_DURATION
        assert flat_foot_gait.STEP_LENGTH_RANGE[0] <= length <= flat_foot_gait.STEP_LENGTH_RANGE[1]
        assert flat_foot_gait.SPEED_RANGE[0] <= speed <= flat_foot_gait.SPEED_RANGE[1]


def test_the_packaged_exoskeleton_library_gives_checked_gaits_of_the_empty_exoskeleton_without_a_solve(monkeypatch):
    gaits = _without_ipopt(monkeypatch, FlatFootGaitProblem, lambda: speed_library.load_speed_gaits("atalante"))
    table = SpeedGaits.from_gaits(gaits)
    assert table.speeds == tuple(speed_library.default_speeds("atalante"))
    for gait in gaits:
        assert "subject" not in gait.targets and gait.step_duration == flat_foot_gait.DEFAULT_STEP_DURATION
        assert gait.metrics["step_length"] == pytest.approx(gait_speed(gait) * gait.step_duration, abs=1e-8)
        check_on_model(gait, complete=True)
    blend = table.gait_for(0.26)         # a time-phase blend: step duration and targets kept
    assert blend.step_duration == flat_foot_gait.DEFAULT_STEP_DURATION and blend.targets["speed"] == 0.26


def test_a_library_without_the_gaits_wearer_is_refused_naming_the_wearers_it_has():
    with pytest.raises(LibraryError, match=r"no gaits for the 1.75 m, 70 kg wearer, only for no wearer"):
        speed_library.load_speed_gaits("atalante", wearer=WEARER)
    with pytest.raises(LibraryError, match="no gaits for the 1.75 m, 70 kg wearer"):
        speed_library.load_speed_gaits("amber3m", wearer=WEARER)


def test_gaits_of_two_wearers_are_not_blended():
    slow, fast = speed_library.load_speed_gaits("atalante")[6:8]
    other = replace(fast, targets={**fast.targets, "subject": speed_library.wearer_mapping(WEARER)})
    with pytest.raises(SpeedGaitError, match="wearer"):
        interpolate_gaits(slow, other, 0.5, (gait_speed(slow) + gait_speed(fast)) / 2)


def test_a_small_exoskeleton_library_for_a_wearer_builds_from_the_packaged_library_and_loads_for_that_wearer(
        tmp_path):
    path = tmp_path / "wearer.npz"
    library = speed_library.build_library(path, robot="atalante", subject=speed_library.HumanSubject(**WEARER),
                                          speeds=[0.225, 0.25], verbose=False)
    assert library.exact and [entry.targets["speed"] for entry in library.entries] == [0.225, 0.25]
    assert all(entry.subject == speed_library.wearer_mapping(WEARER) for entry in library.entries)
    gaits = speed_library.load_speed_gaits("atalante", path, wearer=WEARER)
    assert [gait_speed(gait) for gait in gaits] == [0.225, 0.25]
    assert speed_library.gait_wearer(gaits[0]) == speed_library.wearer_mapping(WEARER)
    with pytest.raises(LibraryError, match="no gaits for no wearer"):
        speed_library.load_speed_gaits("atalante", path)
    # merged into a copy of the packaged library: the other wearers' gaits are kept beside the new ones
    merged = tmp_path / "merged.npz"
    shutil.copyfile(speed_library.library_file("atalante"), merged)
    before = {speed_library._wearer_label(entry.subject) for entry in GaitLibrary.load(merged).entries}
    speed_library.build_library(merged, robot="atalante", subject=speed_library.HumanSubject(**WEARER),
                                speeds=[0.25], verbose=False, merge=True)
    assert [gait_speed(gait) for gait in speed_library.load_speed_gaits("atalante", merged, wearer=WEARER)] == [0.25]
    assert len(speed_library.load_speed_gaits("atalante", merged)) == len(speed_library.load_speed_gaits("atalante"))
    after = {speed_library._wearer_label(entry.subject) for entry in GaitLibrary.load(merged).entries}
    assert after == before | {"the 1.75 m, 70 kg wearer"}
    with pytest.raises(LibraryError, match="a library of amber3m gaits, not of atalante's"):
        speed_library.build_library(shutil.copyfile(speed_library.library_file("amber3m"), tmp_path / "a.npz"),
                                    robot="atalante", subject=speed_library.HumanSubject(**WEARER), speeds=[0.25],
                                    verbose=False, merge=True)
    rounded = GaitLibrary.load(merged)
    GaitLibrary(rounded.signatures, rounded.entries, robot="atalante").save(tmp_path / "float32.npz")
    with pytest.raises(LibraryError, match="not an exact library of this NLP"):
        speed_library.build_library(tmp_path / "float32.npz", robot="atalante", speeds=[0.25], verbose=False,
                                    merge=True)


@pytest.mark.parametrize("arguments, message", [
    (["--robot", "amber3m", "--subject", "1.75", "70"], "takes no wearer"),
    (["--robot", "atalante", "--subject", "1.75"], "H M or H M THIGH SHANK"),
    (["--robot", "atalante", "--subject", "2.5", "70"], "height"),
    (["--robot", "atalante", "--spacing", "0"], "--spacing must be positive"),
])
def test_the_build_command_refuses_bad_arguments_in_one_line(arguments, message, capsys):
    with pytest.raises(SystemExit) as exit_:
        speed_library.main(["build", *arguments])
    assert exit_.value.code == 2 and message in capsys.readouterr().err


def _without_ipopt(monkeypatch, problem_class, load):
    """``load()`` with the problem class's solve refused: what it returns came without IPOPT."""
    def refuse(*args, **kwargs):
        raise AssertionError("IPOPT was run")

    monkeypatch.setattr(problem_class, "solve", refuse)
    return load()


OUTPUT_TOLERANCE = 1e-3                  # rad: Bezier outputs against the actuated joints at every node


@pytest.mark.parametrize("robot", speed_library.speed_robots())
def test_every_packaged_speed_gait_holds_its_bezier_outputs_at_the_nodes(robot):
    """cmd_vel walks the library's gaits as stored: their outputs hold at every node as a planned gait's do."""
    errors = {round(gait_speed(gait), 3): output_error(gait) for gait in speed_library.load_speed_gaits(robot)}
    worst = max(errors, key=errors.get)
    assert errors[worst] <= OUTPUT_TOLERANCE, f"the {worst} m/s gait's outputs are {errors[worst]:.3e} rad off"
