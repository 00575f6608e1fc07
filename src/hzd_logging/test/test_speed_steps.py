"""Speed per step: the measured mean forward speed of every step from the recorded state, against the
commanded speed (cmd_vel) and the controller's own figure, on a synthetic walk whose per-step speeds are
known; the counting rules (which steps a command owns, when it settled) on hand-made series."""

import dataclasses
import json

import numpy as np
import pytest
from geometry_msgs.msg import Twist
from rclpy.serialization import serialize_message
from std_msgs.msg import UInt32

from hzd_logging import analysis, speed_steps, synthetic
from hzd_logging import bag as bagfmt

BASE_NS = 1_700_000_000_000_000_000
START_SPEED = 0.38
# (footstrike count at arrival, speed): the last is below the library's range and clamped to its low end
COMMANDS = ((3, 0.45), (8, 0.6), (14, 0.3))
LIMITS = (0.35, 0.95)
MAX_CHANGE = 0.1           # m/s per step, as the controller's rate limit
ATTRACTION = 0.4           # of the speed error left after each step on a new gait
HISTORY_ERROR = 3e-3       # m/s: the controller's own per-step speeds are off by this, so a copy of them shows


def take_over_plan() -> list[tuple[int, float]]:
    """(footstrike, gait speed) of every take-over the commands cause, rate limited as the controller does."""
    plan, running = [], START_SPEED
    for count, speed in COMMANDS:
        target, step = float(np.clip(speed, *LIMITS)), count + 1
        while abs(running - target) > 1e-9:
            running = running + float(np.clip(target - running, -MAX_CHANGE, MAX_CHANGE))
            plan.append((step, round(running, 4)))
            step += 1
    return plan


def per_step_speeds(steps: int) -> np.ndarray:
    """Speed of step k (index k, ending at footstrike k): the gait's, approached step by step after it took over."""
    gait = dict(take_over_plan())
    speeds, gait_speed, speed = np.zeros(steps + 1), START_SPEED, START_SPEED
    for k in range(1, steps + 1):
        gait_speed = gait.get(k - 1, gait_speed)         # a gait taking over at footstrike k-1 walks step k
        speed = gait_speed + (speed - gait_speed) * ATTRACTION
        speeds[k] = speed
    return speeds


@pytest.fixture(scope="module")
def walk():
    """A synthetic run whose forward position walks ``per_step_speeds`` (steps end at its impacts)."""
    run = synthetic.make_run(duration=9.0, step_duration=0.4, step_jitter=0.02, seed=5)
    strikes = np.concatenate([[0.0], run.impact_times])
    speeds = per_step_speeds(len(run.impact_times) + 1)
    step = np.searchsorted(strikes, run.t, side="right")        # the step each sample is in (1 from the start)
    start_x = np.concatenate([[0.0], np.cumsum(speeds[1:len(strikes)] * np.diff(strikes))])   # x at each strike
    q, dq = run.q.copy(), run.dq.copy()
    q[:, 0] = start_x[step - 1] + speeds[step] * (run.t - strikes[step - 1])
    dq[:, 0] = speeds[step]
    return dataclasses.replace(run, q=q, dq=dq), speeds


def sample_of(run, time: float) -> int:
    """The first sample at or after ``time``: where the controller sees a footstrike."""
    return int(np.searchsorted(run.t, time))


def write_speed_bag(directory, run, speeds, *, commands=COMMANDS, history_error: float = HISTORY_ERROR, counter=True,
                    burst: float = 0.0):
    """The walk as the controller and a commanding node publish it: the state, the step counter (latched 0,
    then one increment per footstrike, published right after the footstrike's state sample), cmd_vel (each
    command sent mid-step and repeated after each footstrike, one NaN among them) and the controller's
    diagnostics with its take-overs and its own per-step speeds (off by ``history_error``); ``counter``:
    False leaves the step counter out; ``burst`` (s): the recorder receives the state in bursts that far
    apart (as on a loaded machine), the counter and the commands at once, before the samples sent before
    them. Publish times are the send times."""
    strike_samples = [sample_of(run, t) for t in run.impact_times]
    count_at = np.searchsorted(strike_samples, np.arange(len(run.t)), side="right")   # footstrikes so far
    plan, sent = take_over_plan(), {}
    with bagfmt.BagWriter(directory) as writer:
        for topic, kind in (("/controller/state", "sensor_msgs/msg/JointState"),
                            ("/cmd_vel", "geometry_msgs/msg/Twist"), ("/controller/step_count", "std_msgs/msg/UInt32"),
                            ("/diagnostics", "diagnostic_msgs/msg/DiagnosticArray")):
            writer.add_topic(topic, kind)
        if counter:
            writer.write("/controller/step_count", serialize_message(UInt32(data=0)), BASE_NS - 10**9)
        for i in range(len(run.t)):
            stamp, count = BASE_NS + int(round(run.t[i] * 1e9)), int(count_at[i])
            received = BASE_NS + int(np.ceil(run.t[i] / burst) * burst * 1e9) + i * 1000 if burst else stamp
            writer.write("/controller/state", serialize_message(synthetic.state_message(run, i, stamp)), received,
                         publish_time=stamp)
            if counter and i in strike_samples:
                writer.write("/controller/step_count", serialize_message(UInt32(data=count)), stamp + 200_000,
                             publish_time=stamp + 200)
            since_strike = run.t[i] - (run.impact_times[count - 1] if count else 0.0)
            current = [speed for arrival, speed in commands if arrival <= count]
            if current and abs(since_strike - 0.1) < 5e-4 and sent.get(count) is None:
                sent[count] = current[-1]
                writer.write("/cmd_vel", serialize_message(twist(current[-1])), stamp + 300_000,
                             publish_time=stamp + 300)
                if count == 10:
                    writer.write("/cmd_vel", serialize_message(twist(float("nan"))), stamp + 400_000,
                                 publish_time=stamp + 400)
            if i % 200 == 0:
                writer.write("/diagnostics", serialize_message(synthetic.diagnostics_message(
                    stamp, controller_values(count, plan, speeds, history_error))), stamp)
    return sent


def twist(speed: float) -> Twist:
    message = Twist()
    message.linear.x = speed
    return message


def controller_values(count: int, plan, speeds, history_error: float) -> dict:
    overs = [(step, speed) for step, speed in plan if step <= count]
    history = [[k, round(float(speeds[k]) + history_error, 4)] for k in range(max(2, count - 15), count + 1)]
    values = {"mode": "walking", "steps": count, "speed_library": "synthetic library",
              "speed_range_low": f"{LIMITS[0]:.4f}", "speed_range_high": f"{LIMITS[1]:.4f}",
              "speed_gait": f"{overs[-1][1] if overs else START_SPEED:.4f}",
              "speed_gait_step": str(overs[-1][0]) if overs else "", "speed_step_history": json.dumps(history)}
    return values


@pytest.fixture(scope="module")
def analysed(walk, tmp_path_factory):
    run, speeds = walk
    directory = tmp_path_factory.mktemp("speed") / "walk"
    write_speed_bag(directory, run, speeds)
    summary = analysis.analyse(analysis.load_run(directory))
    files = analysis.write_outputs(summary, directory.parent / "plots")
    return summary, files


def test_every_step_s_speed_is_measured_from_the_recorded_state(walk, analysed):
    run, speeds = walk
    summary, _ = analysed
    speed = summary["speed"]
    measured = {row["step"]: row["measured"] for row in speed["steps"]}
    # step 1 began at the counter's latched value, not at a footstrike: it is not a step
    assert sorted(measured) == list(range(2, len(run.impact_times) + 1))
    # footstrikes are seen at the first 1 ms sample after them, so a step's window is off by up to 1 ms
    # at each end: the speed change across a footstrike (at most 0.1 m/s) over ~0.4 s steps, 0.5 mm/s
    for step, value in measured.items():
        assert value == pytest.approx(speeds[step], abs=5e-4), step
    assert speed["footstrikes_from"] == "the controller's step count"
    assert speed["last_footstrike"] == len(run.impact_times)
    # independent of the controller's own figure, which it is compared with (that one is 3 mm/s off here)
    agreement = speed["controller_agreement"]
    assert agreement["steps"] == len(measured)
    assert agreement["median_abs_diff"] == pytest.approx(HISTORY_ERROR, abs=5e-4)


def test_commands_take_overs_and_settling_are_found(walk, analysed):
    _, speeds = walk
    speed = analysed[0]["speed"]
    assert [(c["step"], c["speed"]) for c in speed["commands"]] == list(COMMANDS)      # repeats and NaN dropped
    assert speed["cmd_vel_non_finite"] == 1 and speed["limits"] == list(LIMITS)
    plan = take_over_plan()
    assert [(o["step"], o["speed"]) for o in speed["take_overs"]] == plan
    for row, (count, commanded) in zip(speed["segments"], COMMANDS, strict=True):
        target = max(commanded, LIMITS[0])
        own = [step for step, value in plan if step > count and abs(value - target) < 1e-6]
        assert row["target"] == pytest.approx(target) and row["command_step"] == count
        assert row["first_take_over"] == count + 1 and row["reached_step"] == own[0]
        assert row["steps"][0] == count + 2            # the first step begun after the command
        errors = [abs(speeds[k] / target - 1) for k in row["steps"]]
        settled = next(i for i in range(len(errors)) if all(e <= 0.05 for e in errors[i:]))
        assert row["settle_steps"] == settled + 1 and row["settle_steps"] > 1
        assert row["last_mean"] == pytest.approx(np.mean([speeds[k] for k in row["steps"][-3:]]), abs=5e-4)
    by_step = {row["step"]: row for row in speed["steps"]}
    assert by_step[COMMANDS[1][0] + 1]["commanded"] == COMMANDS[0][1]      # the step the command arrived in
    assert by_step[COMMANDS[1][0] + 2]["commanded"] == COMMANDS[1][1]
    clamped = by_step[COMMANDS[2][0] + 2]
    assert clamped["error"] == pytest.approx(clamped["measured"] / LIMITS[0] - 1)


def test_the_figure_and_the_report_show_the_speed_profile(analysed):
    summary, files = analysed
    assert "speed_per_step.png" in files and files["speed_per_step.png"].stat().st_size > 10_000
    text = files["summary.txt"].read_text()
    assert "speed per step (" in text and "0.300 m/s (clamped to 0.350) at footstrike 14" in text
    assert "first gait towards it at footstrike 9, its gait took over at footstrike 10" in text
    html = files["report.html"].read_text()
    assert "Speed per commanded speed" in html and 'id="speed_per_step.png"' in html
    assert json.loads(files["summary.json"].read_text())["speed"]["segments"][1]["reached_step"] == 10


def test_receive_times_in_bursts_still_find_each_footstrike_s_sample(walk, tmp_path):
    """The counter is published right after its footstrike's state sample: the footstrike's time is that
    sample's stamp, though the recorder received the sample up to 50 ms after the counter."""
    run, speeds = walk
    write_speed_bag(tmp_path / "walk", run, speeds, burst=0.05)
    speed = analysis.analyse(analysis.load_run(tmp_path / "walk"))["speed"]
    for row in speed["steps"]:
        assert row["measured"] == pytest.approx(speeds[row["step"]], abs=5e-4), row
    assert [(c["step"], c["speed"]) for c in speed["commands"]] == list(COMMANDS)


def test_without_the_step_counter_the_footstrikes_are_the_impacts_found_in_the_state(walk, tmp_path):
    run, speeds = walk
    write_speed_bag(tmp_path / "walk", run, speeds, counter=False)
    speed = analysis.analyse(analysis.load_run(tmp_path / "walk"))["speed"]
    assert speed["footstrikes_from"] == "impacts (numbered from 1)"
    measured = {row["step"]: row["measured"] for row in speed["steps"]}
    assert sorted(measured) == list(range(2, len(run.impact_times) + 1))
    for step, value in measured.items():         # the impacts found are within 1.5 ms of the real ones
        assert value == pytest.approx(speeds[step], abs=1e-3), step
    assert [(c["step"], c["speed"]) for c in speed["commands"]] == list(COMMANDS)


def test_without_cmd_vel_there_is_no_speed_figure(walk, tmp_path):
    run, speeds = walk
    write_speed_bag(tmp_path / "walk", run, speeds, commands=())
    summary = analysis.analyse(analysis.load_run(tmp_path / "walk"))
    files = analysis.write_outputs(summary, tmp_path / "plots")
    assert "speed" not in summary and "speed_per_step.png" not in files
    assert "Speed per step" not in files["report.html"].read_text()


def test_settling_counts_the_steps_until_every_later_one_is_within_tolerance():
    assert speed_steps.settle_steps([0.40, 0.58, 0.59, 0.61, 0.60], 0.6) == 2
    assert speed_steps.settle_steps([0.60, 0.50, 0.60], 0.6) == 3           # a stumble restarts the count
    assert speed_steps.settle_steps([0.60, 0.60, 0.50], 0.6) is None
    assert speed_steps.settle_steps([], 0.6) is None


def test_a_command_owns_the_steps_begun_under_it_and_a_later_take_over_is_the_next_command_s():
    changes = speed_steps.command_changes([(3, 0.45), (4, 0.45), (4, 0.4502), (8, 0.6)])
    assert changes == [(3, 0.45), (8, 0.6)]
    assert [speed_steps.commanded_for(k, changes) for k in (4, 5, 9, 10)] == [None, 0.45, 0.45, 0.6]
    speeds = {k: 0.45 for k in range(2, 14)}
    rows = speed_steps.segments(changes, speeds, [(9, 0.55), (10, 0.6)])
    assert rows[0]["steps"] == [5, 6, 7, 8, 9] and rows[0]["reached_step"] is None
    assert rows[0]["first_take_over"] is None
    assert (rows[1]["first_take_over"], rows[1]["reached_step"]) == (9, 10) and rows[1]["settle_steps"] is None


def test_step_speeds_skip_a_missing_footstrike():
    stamp = np.linspace(0.0, 3.0, 3001)
    speeds = speed_steps.step_speeds(stamp, 0.5 * stamp, np.array([1, 2, 4, 5]), np.array([0.5, 1.0, 2.0, 2.5]))
    assert speeds == pytest.approx({2: 0.5, 5: 0.5})
