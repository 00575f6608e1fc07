"""Gaits for a commanded speed: interpolation in the shipped AMBER speed library, the rate limit, the
command rules and the schedule of requests (no ROS: what controller_node runs at each footstrike)."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from hzd_core.bezier import bezier
from hzd_core.control import GaitTracker
from hzd_core.gait_blend import (
    SpeedCommand,
    SpeedGaitError,
    SpeedGaits,
    SpeedRegulator,
    SpeedSchedule,
    SpeedStep,
    gait_speed,
    interpolate_gaits,
    next_speed,
    next_step,
)
from hzd_core.gait_model_check import check_on_model
from hzd_core.planning import PlanRequest, plan_gait
from hzd_core.trajopt import speed_library


@pytest.fixture(scope="module")
def table() -> SpeedGaits:
    return SpeedGaits.from_gaits(speed_library.load_speed_gaits("amber3m"))


def test_the_shipped_library_covers_its_measured_range_with_checked_gaits(table):
    low, high = speed_library.speed_bounds("amber3m")
    assert (low, high) == (0.3, 1.0)
    # measured: 0.3 m/s solves to another kind of gait (left out), 1.0 m/s does not converge
    assert table.speeds[0] == pytest.approx(0.35) and table.speeds[-1] == pytest.approx(0.95)
    assert table.interval == pytest.approx(speed_library.DEFAULT_SPACING)
    for gait in table.gaits:
        check_on_model(gait, complete=True)          # every figure, as the planner's own cache insists
        assert gait.metrics["mean_speed"] == pytest.approx(gait_speed(gait), abs=1e-6)


def test_a_speed_at_an_entry_walks_that_entry(table):
    assert table.gait_for(table.speeds[3]) is table.gaits[3]


def test_a_blend_mixes_coefficients_and_duration_and_passes_what_applies_to_it(table):
    slow, fast = table.gaits[2], table.gaits[3]
    speed = (gait_speed(slow) + gait_speed(fast)) / 2 + 0.01
    weight = (speed - gait_speed(slow)) / (gait_speed(fast) - gait_speed(slow))
    gait = table.gait_for(speed)
    assert np.allclose(gait.alpha, (1 - weight) * slow.alpha + weight * fast.alpha)
    assert gait.step_duration == pytest.approx((1 - weight) * slow.step_duration + weight * fast.step_duration)
    assert gait.targets["speed"] == pytest.approx(speed) and gait_speed(gait) == pytest.approx(speed)
    # it claims nothing a blend does not satisfy: no contact forces, gains or saltation norm to check against
    assert "contact_force" not in gait.trajectory
    assert "output_gains" not in gait.metrics and "saltation_norm" not in gait.metrics
    names = {figure.name for figure in check_on_model(gait)}
    assert names == {"post_impact", "step_duration", "output_error"}
    # the outputs are the blend of the outputs (Bezier curves are linear in their coefficients)
    for tau in (0.0, 0.3, 1.0):
        expected = (1 - weight) * bezier(slow.alpha, tau) + weight * bezier(fast.alpha, tau)
        assert np.allclose(bezier(gait.alpha, tau), expected)
    GaitTracker.from_gait(gait)


def test_every_speed_in_the_range_gives_a_gait(table):
    for speed in np.linspace(table.low, table.high, 25):
        assert gait_speed(table.gait_for(speed)) == pytest.approx(speed)


def test_speeds_outside_the_library_are_clamped_zero_walks_the_slowest_gait(table):
    assert table.gait_for(0.0) is table.gaits[0]
    assert table.gait_for(-5.0) is table.gaits[0]
    assert table.gait_for(7.0) is table.gaits[-1]
    assert table.nearest(0.52) is table.gaits[int(np.argmin(np.abs(np.array(table.speeds) - 0.52)))]


def test_a_step_length_command_is_the_slowest_speed_whose_gait_takes_that_step(table):
    lengths = [gait.metrics["step_length"] for gait in table.gaits]
    for speed, length in zip(table.speeds, lengths, strict=True):
        if length == max(lengths[: table.speeds.index(speed) + 1]):     # on the rising part
            assert table.speed_for_step_length(length) == pytest.approx(speed)
    middle = (lengths[3] + lengths[4]) / 2
    speed = table.speed_for_step_length(middle)
    assert table.speeds[3] < speed < table.speeds[4]
    assert table.gait_for(speed).metrics["step_length"] == pytest.approx(middle, rel=1e-3)
    assert table.speed_for_step_length(0.0) == table.low and table.speed_for_step_length(-1.0) == table.low
    assert table.speed_for_step_length(10.0) == table.speeds[int(np.argmax(lengths))]
    assert table.step_length_range() == (lengths[0], max(lengths))
    # where the step stops growing with speed, the first speed that reaches a length is taken
    falling = [i for i in range(1, len(lengths)) if lengths[i] < lengths[i - 1]]
    if falling:
        i = falling[0]
        assert table.speed_for_step_length(lengths[i]) < table.speeds[i]


def test_a_library_without_step_lengths_refuses_step_length_commands(table):
    stripped = [replace(gait, metrics={k: v for k, v in gait.metrics.items() if k != "step_length"})
                for gait in table.gaits]
    with pytest.raises(SpeedGaitError, match="step length"):
        SpeedGaits.from_gaits(stripped).speed_for_step_length(0.2)


def test_an_exact_solve_becomes_an_entry_and_the_blends_around_it_use_it(table):
    result = plan_gait(PlanRequest(robot="amber3m", w1=1.0, w2=1.0, speed=0.575))
    assert result.success, result.message
    exact = result.gait
    grown = table.with_gait(exact)
    assert len(grown.speeds) == len(table.speeds) + 1 and 0.575 in grown.speeds
    assert grown.gait_for(0.575) is exact
    blend = grown.gait_for(0.56)
    assert blend.metrics["interpolated_from"] == [0.55, 0.575]
    assert grown.snap(0.579, 0.01) == 0.575 and grown.snap(0.59, 0.01) == 0.59
    assert table.with_gait(table.gait_for(0.55)).speeds == table.speeds          # an entry replaced by itself


def test_a_gait_of_another_kind_or_outside_the_range_is_not_made_an_entry(table):
    with pytest.raises(SpeedGaitError, match="outside"):
        table.with_gait(replace(table.gaits[-1], targets={**table.gaits[-1].targets, "speed": 1.2}))
    other = replace(table.gait_for(0.575), relabel=table.gaits[0].relabel[::-1].copy())
    with pytest.raises(SpeedGaitError, match="relabel"):
        table.with_gait(other)


def test_the_next_step_is_the_blend_an_entry_within_the_deadband_or_the_nearest_entry_when_refused(table):
    chosen = next_step(SpeedSchedule(0.5, 0.1), table, 0.58)
    assert chosen.step == SpeedStep(pytest.approx(0.58), pytest.approx(0.58)) and not chosen.refused
    assert chosen.gait.metrics["interpolated_from"] == [0.55, 0.6]
    snapped = next_step(SpeedSchedule(0.5, 0.1), table, 0.595)
    assert snapped.step.reference == pytest.approx(0.595) and snapped.gait is table.gaits[table.speeds.index(0.6)]
    assert next_step(SpeedSchedule(0.5, 0.1), table, None) is None
    broken = list(table.gaits)
    i = table.speeds.index(0.6)
    broken[i] = replace(broken[i], alpha=broken[i].alpha + 0.05)           # its outputs miss its joints
    refused = next_step(SpeedSchedule(0.5, 0.1), SpeedGaits.from_gaits(broken), 0.58)
    assert "refused" in refused.refused and refused.gait is broken[i]
    assert refused.step == SpeedStep(pytest.approx(0.58), 0.6)


def test_a_blend_whose_outputs_miss_the_joints_is_refused(table):
    slow, fast = table.gaits[2], table.gaits[3]
    q = fast.trajectory["q"].copy()
    q[1:, 3:] += 0.02          # the joints of every node but the first (post-impact) 20 mrad off the outputs
    edited = replace(fast, trajectory={**fast.trajectory, "q": q})
    with pytest.raises(SpeedGaitError, match="output_error"):
        interpolate_gaits(slow, edited, 0.5, 0.5)


def test_gaits_that_differ_in_more_than_numbers_are_not_blended(table):
    slow, fast = table.gaits[2], table.gaits[3]
    with pytest.raises(SpeedGaitError, match="robot"):
        interpolate_gaits(slow, replace(fast, robot="rabbit"), 0.5, 0.5)
    other = replace(fast, phase={**fast.phase, "coefficients": list(np.asarray(fast.phase["coefficients"]) * 2)})
    with pytest.raises(SpeedGaitError, match="phase coefficients"):
        interpolate_gaits(slow, other, 0.5, 0.5)
    with pytest.raises(SpeedGaitError, match="weight"):
        interpolate_gaits(slow, fast, 1.5, 0.5)
    with pytest.raises(SpeedGaitError, match="one speed"):
        SpeedGaits.from_gaits([slow, slow])


def test_the_rate_limit_spreads_a_large_change_over_steps():
    speeds, speed = [], 0.4
    while speed != 0.7:
        speed = next_speed(speed, 0.7, 0.1)
        speeds.append(round(speed, 9))
    assert speeds == [0.5, 0.6, 0.7]
    assert next_speed(0.7, 0.35, 0.1) == pytest.approx(0.6)
    assert next_speed(0.5, 0.55, 0.1) == 0.55
    with pytest.raises(ValueError, match="positive"):
        next_speed(0.5, 0.6, 0.0)


def test_bad_commands_are_refused_or_clamped_and_counted_the_latest_valid_one_wins():
    command = SpeedCommand(0.35, 0.95)
    assert command.offer(math.nan) is not None and command.speed is None
    command.offer(0.5)
    for bad in (math.inf, -math.inf):
        assert "refused" in command.offer(bad)
    assert "linear.x" in command.offer(0.6, (0.0, 0.0, 0.0, 0.0, 0.4))
    assert command.speed == 0.6
    command.offer(-2.0)
    assert (command.speed, command.raw) == (0.35, -2.0)
    command.offer(0.0)
    command.offer(3.0)
    assert command.speed == 0.95
    assert command.offer(0.4, (math.nan,)) is not None and command.speed == 0.95
    assert command.counts == {"received": 9, "accepted": 5, "refused_non_finite": 4, "ignored_components": 1,
                              "clamped": 3, "superseded": 3}


def test_the_schedule_requests_one_step_at_a_time_and_notes_each_take_over():
    schedule = SpeedSchedule(running=0.4, max_change=0.1)
    assert schedule.wanted(None) is None and schedule.wanted(0.4) is None
    assert schedule.wanted(0.65) == SpeedStep(pytest.approx(0.5), pytest.approx(0.5))
    schedule.requested(schedule.wanted(0.65), gait_switches=2)
    assert schedule.wanted(0.65) is None                     # requested already
    assert not schedule.observe(steps=7, gait_switches=2, gait_pending=True)
    assert schedule.observe(steps=8, gait_switches=3, gait_pending=False)
    assert (schedule.running, schedule.pending, schedule.took_over_step) == (0.5, None, 8)
    assert schedule.wanted(0.65).reference == pytest.approx(0.6)
    schedule.requested(schedule.wanted(0.65), gait_switches=3)
    assert schedule.wanted(0.45).reference == pytest.approx(0.45)      # a newer command replaces the pending one
    schedule.requested(schedule.wanted(0.45), gait_switches=3)
    assert schedule.observe(steps=9, gait_switches=4, gait_pending=False)
    assert schedule.running == 0.45 and schedule.wanted(0.45) is None


class StepToStepRobot:
    """The regulator's own model with other numbers: carry-over ``carry``, the gait of a step acting on the
    next, walking ``lag`` m/s slower than its gaits (MuJoCo's AMBER: 1-2 %)."""

    def __init__(self, speed: float, carry: float, lag: float):
        self.speed, self.carry, self.lag, self.gait = speed, carry, lag, speed

    def step(self, gait: float) -> float:
        self.speed = self.carry * self.speed + (1 - self.carry) * (self.gait - self.lag)
        self.gait = gait
        return self.speed


def walk_profile(schedule: SpeedSchedule, robot: StepToStepRobot, profile, steps_each: int):
    """Measured speed of every step while the commands of ``profile`` arrive every ``steps_each`` steps.
    As the controller: after footstrike k the gait for step k + 2 is requested; it takes over at k + 1."""
    measured, walking, pending, switches = [], schedule.running_gait, None, 0
    for k, command in enumerate(c for c in profile for _ in range(steps_each)):
        measured.append(robot.step(walking))
        if pending is not None:
            walking, pending, switches = pending.gait, None, switches + 1
        schedule.observe(k, switches, gait_pending=False)
        pending = schedule.wanted(command, (k, measured[-1]))
        if pending is not None:
            schedule.requested(pending, switches)
    return measured


def steps_to_settle(measured, command, start, end, tolerance=0.05):
    """Steps from ``start`` until every later measured speed before ``end`` is within ``tolerance`` of
    ``command``."""
    late = [i for i in range(start, end) if abs(measured[i] - command) > tolerance * command]
    return (max(late) + 1 - start) if late else 0


@pytest.mark.parametrize("carry, lag", [(0.65, 0.0), (0.65, 0.01), (0.5, 0.005), (0.8, 0.0), (0.4, 0.01)])
def test_the_regulator_settles_a_speed_change_sooner_than_the_gait_of_the_command(carry, lag):
    """The regulator's model says 0.65; the robots keep 0.4-0.8 of a step's error and walk up to 10 mm/s
    slower than their gaits."""
    profile, each = (0.45, 0.6, 0.4), 12
    plain = walk_profile(SpeedSchedule(0.45, 0.1), StepToStepRobot(0.45, carry, lag), profile, each)
    regulator = SpeedRegulator(carry=0.65, max_correction=0.15, low=0.35, high=0.95)
    regulated = walk_profile(SpeedSchedule(0.45, 0.1, regulator), StepToStepRobot(0.45, carry, lag), profile, each)
    for i, command in enumerate(profile[1:], start=1):
        window = (i * each, (i + 1) * each)
        # the step of the command and the two after it cannot change yet: the gait for the command walks the
        # second step after it, and a gait acts on the step after its own
        settle, settle_plain = steps_to_settle(regulated, command, *window), steps_to_settle(plain, command, *window)
        assert settle <= (5 if carry == 0.65 else 9), (carry, lag, regulated)
        # a robot that forgets faster than the model says needs no help: the regulator overshoots a little
        assert settle < settle_plain if carry >= 0.65 else settle <= settle_plain + 1, (carry, regulated, plain)
    if carry == 0.65:
        assert abs(regulated[-1] - 0.4) <= lag + 1e-6
def test_the_regulator_bounds_its_correction_and_the_library_range_and_ignores_what_it_cannot_use():
    regulator = SpeedRegulator(carry=0.65, max_correction=0.1, low=0.35, high=0.95)
    assert regulator.gait_for(0.6, (3, 0.45), walking=0.45) == pytest.approx(0.7)      # wants 0.879
    assert regulator.gait_for(0.36, (4, 0.9), walking=0.9) == pytest.approx(0.35)      # the library's low end
    assert regulator.gait_for(0.5, None, walking=0.5) == 0.5                           # nothing measured
    assert regulator.gait_for(0.5, (5, math.nan), walking=0.5) == 0.5
    assert SpeedRegulator(carry=0.0, max_correction=0.1).gait_for(0.5, (6, 0.3), walking=0.3) == 0.5
    for carry, correction in ((1.0, 0.1), (-0.1, 0.1), (0.5, -1.0)):
        with pytest.raises(ValueError):
            SpeedRegulator(carry=carry, max_correction=correction)


def test_a_regulated_schedule_does_not_request_a_gait_for_a_correction_within_the_deadband():
    schedule = SpeedSchedule(0.5, 0.1, SpeedRegulator(carry=0.65, max_correction=0.1))
    assert schedule.wanted(0.5, (1, 0.5)) is None                   # on the command: nothing to change
    assert schedule.wanted(0.5, (2, 0.49)) is None                  # 10 mm/s slow: 8 mm/s of correction
    wanted = schedule.wanted(0.5, (3, 0.48))                        # 20 mm/s slow: a correction
    assert wanted.reference == 0.5 and wanted.gait > 0.5


def test_a_built_library_keeps_one_family_of_gaits_and_loads_back_checked(tmp_path, capsys):
    path = tmp_path / "speeds.npz"
    library = speed_library.build_library(path, speeds=[0.3, 0.35, 0.4], verbose=False)
    # 0.3 m/s solves to another kind of gait (0.32 s steps): no blend with 0.35 m/s passes, so it is left out
    assert [entry.targets["speed"] for entry in library.entries] == [0.35, 0.4]
    assert "LEFT OUT 0.3 m/s" in capsys.readouterr().out
    gaits = speed_library.load_speed_gaits("amber3m", path)
    assert [gait_speed(gait) for gait in gaits] == [0.35, 0.4]
    for gait in gaits:
        check_on_model(gait, complete=True)


def test_a_library_without_speed_entries_or_of_another_robot_is_refused(tmp_path):
    from hzd_core.planar import library as amber_library
    from hzd_core.trajopt.gait_library import LibraryError

    with pytest.raises(LibraryError, match="no entry with a speed target"):
        speed_library.load_speed_gaits("amber3m", amber_library.library_file("amber3m"))
    with pytest.raises(LibraryError, match="not of rabbit"):
        speed_library.load_speed_gaits("rabbit", speed_library.library_file("amber3m"))
    with pytest.raises(LibraryError, match="cannot be read"):
        speed_library.load_speed_gaits("amber3m", tmp_path / "missing.npz")
