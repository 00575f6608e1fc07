"""The speed study: a profile walked with a speed library in MuJoCo, steered as the controller node steers,
the subcommand's argument errors, and the statistics on inputs whose answer is known."""

import pytest

from hzd_core.evaluation.speed_study import (
    Condition,
    SpeedProfile,
    SteeringRules,
    compare,
    exposure,
    fall_phase,
    speed_error,
    survival,
    walk_profile,
)
from hzd_core.gait_blend import DEFAULT_MAX_CHANGE, DEFAULT_MAX_CORRECTION
from hzd_core.trajopt import speed_library
from hzd_planner.evaluate_cli import main

LIBRARY = str(speed_library.library_file("amber3m"))


def test_a_short_profile_walks_and_each_change_takes_over_at_the_next_footstrike():
    profile = SpeedProfile("short", (0.45, 0.65, 0.5), 3)
    run = walk_profile(LIBRARY, profile, "flat", rules=SteeringRules(carry=0.0))
    assert run["walked"] and run["steps"] == 9 and run["fell_in"] is None and run["blend_errors"] == 0
    commands, references = [s[0] for s in run["per_step"]], [s[1] for s in run["per_step"]]
    assert commands == [0.45] * 3 + [0.65] * 3 + [0.5] * 3
    # the command given at footstrike 3 is requested then and walked from footstrike 4, 0.1 m/s a step
    assert references == pytest.approx([0.45, 0.45, 0.45, 0.45, 0.55, 0.65, 0.65, 0.55, 0.5])
    measured = [s[3] for s in run["per_step"]]
    assert all(m is not None for m in measured)
    assert measured[2] == pytest.approx(0.45, rel=0.1) and measured[6] > measured[2] + 0.08


def test_the_regulator_walks_a_corrected_gait_for_the_same_reference():
    profile = SpeedProfile("up", (0.45, 0.6), 3)
    run = walk_profile(LIBRARY, profile, "flat")            # the node's regulator (the robot's carry-over)
    assert run["walked"]
    step = run["per_step"][4]                                # the first step at the 0.55 m/s reference
    assert step[1] == pytest.approx(0.55) and step[2] > step[1] + 0.05


def test_profiles_and_conditions_parse_and_refuse_in_one_line():
    profile = SpeedProfile.parse("harsh=0.35,0.9@8/0.25")
    assert (profile.speeds, profile.hold, profile.max_change, profile.steps) == ((0.35, 0.9), 8, 0.25, 16)
    assert [profile.command_at(k) for k in (0, 7, 8, 30)] == [0.35, 0.35, 0.9, 0.9]
    assert SpeedProfile.parse(profile.spec) == profile
    condition = Condition.parse("rough:0.01+combined=2")
    assert (condition.terrain, condition.axis, condition.level, condition.random) == ("rough:0.01", "combined", 2, True)
    assert not Condition.parse("flat+delay=0.005").random and not Condition.parse("flat").random
    for bad in ("mild", "mild=0.4@", "mild=0.4,x@3", "mild=0.4@0", "mild=-0.4@3", "mild=0.4@3/0"):
        with pytest.raises(ValueError, match="profile"):
            SpeedProfile.parse(bad)
    for bad in ("flat+wind=3", "flat+inertial", "flat+inertial=big", "flat+combined=7", "flat+protocol=1"):
        with pytest.raises(ValueError):
            Condition.parse(bad)


@pytest.mark.parametrize("arguments, message", [
    (["--profiles", "mild=0.4"], "bad profile"),
    (["--conditions", "flat+wind=2"], "bad condition"),
    (["--libraries", "1:x"], "--libraries takes W1:W2 pairs"),
    (["--libraries", "1:-1"], "weights must be >= 0"),
    (["--libraries", "missing.npz"], "missing.npz: no such file"),
    (["--robot", "walker"], "no speed library for 'walker'"),
    (["--profiles", "a=0.4@2", "a=0.5@2"], "--profiles: given more than once: a"),
    (["--carry", "1.5"], "carry must be in [0, 1)"),
])
def test_the_subcommand_refuses_bad_arguments_with_one_line(arguments, message, tmp_path, capsys):
    assert main(["speed-study", "--out", str(tmp_path / "out"), "--libraries", LIBRARY, *arguments]) == 2
    error = capsys.readouterr().err.strip()
    assert message in error and len(error.splitlines()) == 1
    assert not (tmp_path / "out").exists()          # nothing ran, nothing written


def test_the_study_steers_with_the_controllers_defaults():
    """gait_blend's defaults, which controller_node's parameters take too, and the robot's measured carry-over."""
    assert SteeringRules().max_correction == DEFAULT_MAX_CORRECTION
    assert SpeedProfile.parse("p=0.4,0.6@3").max_change == DEFAULT_MAX_CHANGE
    assert SteeringRules().carry is None                                    # the robot's figure
    assert SteeringRules().carry_for("amber3m") == speed_library.step_carry("amber3m") > 0


# ---------------------------------------------------------------------- statistics on known inputs
def _run(seed, walked, steps, condition="flat", fell_at_step=None, per_step=()):
    return {"profile": "p", "condition": condition, "seed": seed, "walked": walked, "steps": steps,
            "fell_at_step": fell_at_step, "per_step": list(per_step), "failure": "" if walked else "fell: hip 0.5 m"}


def test_paired_comparison_counts_the_discordant_runs_and_the_step_differences():
    first = [_run(0, True, 20), _run(1, True, 20), _run(2, False, 5), _run(3, True, 20), _run(4, True, 20)]
    second = [_run(0, False, 10), _run(1, False, 12), _run(2, False, 9), _run(3, True, 20), _run(5, False, 1)]
    result = compare(first, second)
    # pairs: seeds 0-3 (seed 4 and 5 have no partner); only the first walked in 2, only the second in none
    assert (result["pairs"], result["only_first_walked"], result["only_second_walked"]) == (4, 2, 0)
    assert result["p"] == pytest.approx(0.5)             # two-sided exact binomial of 2 of 2 discordant pairs
    assert result["mean_step_difference"] == pytest.approx((10 + 8 - 4 + 0) / 4)
    assert (result["first_more_steps"], result["second_more_steps"]) == (2, 1)
    assert compare(first, [_run(9, True, 20)]) is None


def test_survival_has_the_wilson_interval():
    cell = survival([_run(k, k < 8, 20) for k in range(10)])
    assert (cell["walked"], cell["n"], cell["survival"]) == (8, 10, 0.8)
    assert (cell["wilson_low"], cell["wilson_high"]) == pytest.approx((0.490, 0.943), abs=1e-3)


def _steps(references, commands=None, measured=None):
    commands = commands or references
    measured = measured or [None] * len(references)
    return [[c, r, r, m] for c, r, m in zip(commands, references, measured, strict=True)]


def test_a_fall_is_placed_at_the_start_near_a_switch_or_in_steady_walking():
    rows = _steps([0.4, 0.4, 0.4, 0.4, 0.5, 0.6, 0.6, 0.6, 0.6, 0.6])
    steps = [{"reference": r[1]} for r in rows]
    assert [fall_phase(steps, k) for k in range(10)] == ["start"] * 3 + ["steady"] + ["switch"] * 4 + ["steady"] * 2
    runs = [_run(0, False, 6, fell_at_step=6, per_step=rows[:7]), _run(1, True, 10, per_step=rows)]
    cells = exposure(runs)
    assert {phase: (c["steps"], c["falls"]) for phase, c in cells.items()} == {
        "start": (6, 0), "switch": (7, 1), "steady": (4, 0)}
    assert cells["switch"]["falls_per_100_steps"] == pytest.approx(100 / 7, abs=1e-3)
    assert exposure(runs, window=1)["steady"]["falls"] == 1     # step 6 is 1 step after the last change


def test_speed_error_and_settling_after_a_change():
    commands = [0.4] * 4 + [0.6] * 6
    references = [0.4] * 5 + [0.5] + [0.6] * 4
    measured = [0.38, 0.39, 0.40, 0.41, 0.40, 0.45, 0.52, 0.58, 0.60, 0.66]
    result = speed_error([_run(0, True, 10, per_step=_steps(references, commands, measured))])
    # steady steps at their command: 3 (0.41 vs 0.4) and 9 (0.66 vs 0.6), not 4 (still the 0.4 m/s gait);
    # the change at step 4 is first within 5 % at step 7
    assert result["steady_steps"] == 2 and result["mean_abs_error"] == pytest.approx((0.01 + 0.06) / 2)
    assert result["within_5_percent"] == 0.5
    assert result["median_steps_to_settle"] == 3 and result["changes_never_settled"] == 0
