"""The demo walks a speed profile: AMBER-3M steered on cmd_vel through the real processes (planner, recorder,
controller, simulated board), the bag holding the commands, and hzd-analyze finding from the recorded state
the switches and the speed of every step.

The analysis measures each step's speed from the bag's state at the footstrikes of the recorded step counter;
the controller measures it from the same samples in its own process (``speed_step_history`` on /diagnostics,
which the demo collects live). They are two routes to one number: the bag's footstrike is the stamp of the
newest state sample published before the counter (the controller publishes the counter right after the
footstrike's sample), by the middleware's publish times. Measured over two 32-step demos and three runs of
this test: at most 0.05 mm/s apart, the controller's rounding to 0.1 mm/s (by receive times instead, 1.03
and 0.31 mm/s, and a command counted one footstrike early in 1 run of 3). A footstrike one 1 ms tick off
would move a step's mean speed by up to ~0.7 mm/s ((speed at the footstrike - mean speed) x 1 ms / the
step's 0.43 s); the test allows 1 mm/s.
"""

from __future__ import annotations

import json

import numpy as np
from support import DEMO_STALE_TIMEOUT
from test_walk_end_to_end import run_demo

from hzd_logging import bag as bagfmt

PROFILE = (0.45, 0.6)
STEPS_PER_SPEED = 8
LEAD_IN = 2                     # the demo's footstrikes on the planned gait before the first command
AGREEMENT = 0.001               # m/s between the bag's per-step speed and the controller's own (see above)


def test_the_demo_walks_a_speed_profile_and_the_analysis_finds_its_switches_and_speeds(tmp_path):
    out = tmp_path / "demo"
    summary = run_demo(out, tmp_path / "cache", "--stale-timeout", DEMO_STALE_TIMEOUT,
                       "--speed-profile", ",".join(map(str, PROFILE)), "--steps-per-speed", str(STEPS_PER_SPEED),
                       timeout=600)
    profile = summary["speed_profile"]
    assert profile["cmd_vel"] == "followed", profile
    assert summary["steps"] >= LEAD_IN + len(PROFILE) * STEPS_PER_SPEED       # the walk grew to cover the profile
    sent = [(LEAD_IN + k * STEPS_PER_SPEED, speed) for k, speed in enumerate(PROFILE)]
    assert [tuple(command) for command in profile["commands"]] == sent

    # the bag holds every command the demo sent (one per footstrike from the lead-in on)
    topics = bagfmt.bag_topics(out / "bag")
    assert topics["/cmd_vel"].type == "geometry_msgs/msg/Twist"
    assert topics["/cmd_vel"].message_count >= len(PROFILE) * STEPS_PER_SPEED - 1

    speed = json.loads((out / "analysis" / "summary.json").read_text())["speed"]
    assert [(command["step"], command["speed"]) for command in speed["commands"]] == sent
    segments = speed["segments"]
    for row in segments:
        # the first gait towards a command walks the step after the one it arrived in; the rate limit
        # (0.1 m/s per step) brings the command's own gait one or two footstrikes later
        assert row["first_take_over"] == row["command_step"] + 1, segments
        assert row["command_step"] < row["reached_step"] <= row["command_step"] + 3, segments
    taken = [over["speed"] for over in speed["take_overs"]]
    assert taken[0] == PROFILE[0] and taken[-1] == PROFILE[1] and 0.55 in taken, taken

    # a speed for every step from the first full one, each plausible, and each command's last steps near it.
    # How closely the robot walks a command is tests/test_speed_commands.py's to measure; here a step swings
    # 4-5 % about the command at 0.6 m/s, and the step during which the next command arrives was measured
    # 20 % slow in one run (0.361 m/s at 0.45: 0.54 s instead of 0.44): the mean of the last three was -7.4 %
    # to +1.5 % off the command over seven runs of this test. It allows 12 %.
    measured = {row["step"]: row["measured"] for row in speed["steps"]}
    assert sorted(measured) == list(range(2, speed["last_footstrike"] + 1)), sorted(measured)
    assert all(0.25 < value < 0.8 for value in measured.values()), measured
    for row in segments:
        assert len(row["steps"]) >= STEPS_PER_SPEED - 1 and abs(row["last_error"]) <= 0.12, segments

    # the analysis's figure from the state agrees with the controller's own, as the demo saw it live
    controller = {int(step): value for step, value in profile["controller_speeds"].items()}
    common = sorted(set(controller) & set(measured))
    assert len(common) >= len(measured) - 2, (sorted(controller), sorted(measured))
    differences = np.abs([measured[k] - controller[k] for k in common])
    assert differences.max() <= AGREEMENT, dict(zip(common, differences.round(4), strict=True))
    assert speed["controller_agreement"]["max_abs_diff"] <= AGREEMENT, speed["controller_agreement"]

    assert (out / "analysis" / "speed_per_step.png").stat().st_size > 10_000
    assert "Speed per commanded speed" in (out / "analysis" / "report.html").read_text()


def test_where_the_controller_reports_cmd_vel_disabled_the_demo_says_so_and_walks_its_gait(tmp_path):
    out = tmp_path / "demo"
    # quoted: a bare off is YAML's false, and the parameter is a string
    summary = run_demo(out, tmp_path / "cache", "--stale-timeout", DEMO_STALE_TIMEOUT, "--speed-profile", "0.5",
                       "--steps-per-speed", "30", "--controller-param", "speed_library:='off'", timeout=600)
    assert summary["speed_profile"] == {"cmd_vel": "cmd_vel disabled: speed library off (speed_library)"}
    assert summary["steps"] < LEAD_IN + 30                 # the steps asked for, not the profile's
    cmd_vel = bagfmt.bag_topics(out / "bag").get("/cmd_vel")
    assert cmd_vel is None or cmd_vel.message_count == 0
    assert "speed" not in json.loads((out / "analysis" / "summary.json").read_text())
    assert not (out / "analysis" / "speed_per_step.png").exists()
