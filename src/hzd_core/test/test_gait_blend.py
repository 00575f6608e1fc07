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
    SpeedSchedule,
    gait_speed,
    interpolate_gaits,
    next_speed,
)
from hzd_core.gait_model_check import check_on_model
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
    assert schedule.wanted(0.65) == pytest.approx(0.5)
    schedule.requested(0.5, gait_switches=2)
    assert schedule.wanted(0.65) is None                     # requested already
    assert not schedule.observe(steps=7, gait_switches=2, gait_pending=True)
    assert schedule.observe(steps=8, gait_switches=3, gait_pending=False)
    assert (schedule.running, schedule.pending, schedule.took_over_step) == (0.5, None, 8)
    assert schedule.wanted(0.65) == pytest.approx(0.6)
    schedule.requested(0.6, gait_switches=3)
    assert schedule.wanted(0.45) == pytest.approx(0.45)      # a newer command replaces the pending request
    schedule.requested(0.45, gait_switches=3)
    assert schedule.observe(steps=9, gait_switches=4, gait_pending=False)
    assert schedule.running == 0.45 and schedule.wanted(0.45) is None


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
    from hzd_core.trajopt import amber_library
    from hzd_core.trajopt.gait_library import LibraryError

    with pytest.raises(LibraryError, match="no entry with a speed target"):
        speed_library.load_speed_gaits("amber3m", amber_library.library_file("amber3m"))
    with pytest.raises(LibraryError, match="not of rabbit"):
        speed_library.load_speed_gaits("rabbit", speed_library.library_file("amber3m"))
    with pytest.raises(LibraryError, match="cannot be read"):
        speed_library.load_speed_gaits("amber3m", tmp_path / "missing.npz")
