"""The analysis against synthetic runs with known ground truth (AMBER-3M and an exoskeleton with
Atalante's coordinates): impacts, steps, phase portrait and planned orbit, tracking errors, torques,
loop period; plots, the HTML report and summary files; diagnostics before the shutdown; the CLI."""

import base64
import json
import re

import numpy as np
import pytest
from logging_support import hzd_interfaces_available
from rclpy.serialization import serialize_message
from std_msgs.msg import Header, UInt32

from hzd_logging import analysis, report, synthetic
from hzd_logging import bag as bagfmt

BASE_NS = 1_700_000_000_000_000_000
FIGURES = ("phase_portrait.png", "tracking_errors.png", "torques.png", "steps.png", "loop_period.png")


def stamp_ns(run, i: int) -> int:
    return BASE_NS + int(round(run.t[i] * 1e9))


def write_run_bag(directory, run, *, stance_relative=False, events=None, gait=None, step_counts=False,
                  shutdown_at=None):
    """The synthetic run as the controller would publish it, written straight into a bag.

    ``gait``: an hzd_interfaces/Gait written on /hzd_planner/gait (as the planner latches it);
    ``step_counts``: /controller/step_count (UInt32, one increment per impact, received 1 ms late);
    ``shutdown_at``: s from the start, after which the diagnostics read "damping: stale state"."""
    swap = [0, 1, 2, 5, 6, 3, 4]
    with bagfmt.BagWriter(directory) as writer:
        writer.add_topic("/controller/state", "sensor_msgs/msg/JointState")
        writer.add_topic("/controller/command", "sensor_msgs/msg/JointState")
        writer.add_topic("/diagnostics", "diagnostic_msgs/msg/DiagnosticArray")
        if events is not None:
            writer.add_topic("/controller/events", "std_msgs/msg/Header")
        if gait is not None:
            writer.add_topic("/hzd_planner/gait", "hzd_interfaces/msg/Gait")
            writer.write("/hzd_planner/gait", serialize_message(gait), BASE_NS - 10**9)
        if step_counts:
            writer.add_topic("/controller/step_count", "std_msgs/msg/UInt32")
            writer.write("/controller/step_count", serialize_message(UInt32(data=0)), BASE_NS - 10**9)
        pending_events = list(events or [])
        pending_counts = list(run.impact_times) if step_counts else []
        for i in range(len(run.t)):
            stamp = stamp_ns(run, i)
            state = synthetic.state_message(run, i, stamp)
            if stance_relative and not run.stance_right[i]:      # model labels: R is always the stance leg
                state.position = [state.position[k] for k in swap]
                state.velocity = [state.velocity[k] for k in swap]
            writer.write("/controller/state", serialize_message(state), stamp)
            writer.write("/controller/command", serialize_message(synthetic.command_message(run, i, stamp)), stamp)
            if i % 200 == 0:
                if shutdown_at is not None and run.t[i] > shutdown_at:
                    values, message = {"steps": i // 600, "mode": "damping", "reason": "stale state"}, \
                        "damping: stale state"
                else:
                    values, message = {"steps": i // 600, "mode": "walking"}, "walking"
                writer.write("/diagnostics", serialize_message(
                    synthetic.diagnostics_message(stamp, values, message)), stamp)
            while pending_events and BASE_NS + pending_events[0] * 1e9 <= stamp:
                event_ns = BASE_NS + int(round(pending_events.pop(0) * 1e9))
                header = Header(frame_id="impact")
                header.stamp.sec, header.stamp.nanosec = event_ns // 10**9, event_ns % 10**9
                writer.write("/controller/events", serialize_message(header), stamp)
            while pending_counts and BASE_NS + pending_counts[0] * 1e9 <= stamp:
                pending_counts.pop(0)
                count = len(run.impact_times) - len(pending_counts)
                writer.write("/controller/step_count", serialize_message(UInt32(data=count)), stamp + 1_000_000)


def impacts_from_start(summary) -> np.ndarray:
    return np.array(summary["impact_times"]) - BASE_NS * 1e-9


@pytest.fixture(scope="module")
def run():
    return synthetic.make_run(duration=5.0, seed=2)


@pytest.fixture(scope="module")
def analysed(run, tmp_path_factory):
    directory = tmp_path_factory.mktemp("analysis") / "walk"
    write_run_bag(directory, run)
    summary = analysis.analyse(analysis.load_run(directory))
    files = analysis.write_outputs(summary, directory.parent / "plots")
    return summary, files


def test_impacts_and_steps_match_the_run(run, analysed):
    summary, _ = analysed
    assert summary["impact_source"].startswith("data")
    found = impacts_from_start(summary)
    assert len(found) == len(run.impact_times)
    assert np.allclose(found, run.impact_times, atol=1.5e-3)          # within the 1 ms sample period
    assert np.allclose(summary["step_durations"], run.step_durations, atol=2e-3)
    assert summary["steps"] == len(run.impact_times) - 1
    assert summary["step_duration_mean"] == pytest.approx(np.mean(run.step_durations), abs=1e-3)


def test_phase_portrait_tracking_torques_and_period_match_the_run(run, analysed):
    summary, _ = analysed
    assert summary["phase"]["p_min"] == pytest.approx(-0.19, abs=1e-3)
    assert summary["phase"]["p_max"] == pytest.approx(0.19, abs=2e-3)
    assert summary["phase_portrait"]["steps"] == len(run.impact_times) - 1
    for amplitude, name in zip(run.error_amplitude, synthetic.ACTUATED, strict=True):
        assert summary["tracking"][name]["rms"] == pytest.approx(amplitude / np.sqrt(2), rel=0.01)
        assert summary["tracking"][name]["max_abs"] == pytest.approx(amplitude, rel=1e-3)
    squared = np.sum(run.torque ** 2, axis=1)
    expected = []
    for start, end in zip(run.impact_times[:-1], run.impact_times[1:], strict=True):
        inside = (run.t >= start) & (run.t < end)
        expected.append(np.trapezoid(squared[inside], run.t[inside]))
    assert np.allclose(summary["torque"]["squared_sum_integral_per_step"], expected, rtol=0.01)
    assert summary["torque"]["max_abs"]["q_kneeR"] == pytest.approx(np.abs(run.torque[:, 1]).max())
    assert summary["loop_period"]["p50_ms"] == pytest.approx(1.0, abs=1e-6)
    assert summary["diagnostics_last"]["controller"]["mode"] == "walking"


def test_plots_and_summary_files_are_written(analysed):
    summary, files = analysed
    for name in FIGURES:
        data = files[name].read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000, name
    written = json.loads(files["summary.json"].read_text())
    assert written["impact_times"] == summary["impact_times"]
    text = files["summary.txt"].read_text()
    assert f"impacts: {len(summary['impact_times'])}" in text and "tracking q_hipR: rms" in text


def test_stance_relative_labels_are_split_at_phase_resets(run, tmp_path):
    write_run_bag(tmp_path / "relative", run, stance_relative=True)
    summary = analysis.analyse(analysis.load_run(tmp_path / "relative"))
    assert np.allclose(impacts_from_start(summary), run.impact_times, atol=1.5e-3)


def test_events_topic_gives_the_impact_times(run, tmp_path):
    events = list(run.impact_times + 0.004)          # the controller's own impact detection, 4 ms late
    write_run_bag(tmp_path / "events", run, events=events)
    summary = analysis.analyse(analysis.load_run(tmp_path / "events"))
    assert summary["impact_source"] == "/controller/events"
    assert np.allclose(impacts_from_start(summary), events, atol=1e-6)


def test_cli_writes_outputs_and_reports_a_missing_topic(run, tmp_path, capsys):
    short = synthetic.make_run(duration=1.5, seed=4)
    write_run_bag(tmp_path / "bag", short)
    assert analysis.main([str(tmp_path / "bag"), "-o", str(tmp_path / "out")]) == 0
    assert (tmp_path / "out" / "phase_portrait.png").is_file()
    assert "impacts:" in capsys.readouterr().out
    assert analysis.main([str(tmp_path / "bag"), "--state-topic", "/nothing"]) == 2
    assert "no (or too few) messages on the state topic /nothing" in capsys.readouterr().err


# ------------------------------------------------------------- both robots, with their recorded gait
@pytest.fixture(scope="module", params=synthetic.ROBOTS)
def walked(request, tmp_path_factory):
    """A run of each robot with its planned gait latched on /hzd_planner/gait: analysed, outputs written."""
    if hzd_interfaces_available():
        pytest.skip(hzd_interfaces_available())
    run = synthetic.make_run(duration=2.6, seed=3, robot=request.param)     # 3 steps: default ticks are 0.5 apart
    directory = tmp_path_factory.mktemp(request.param) / "walk"
    write_run_bag(directory, run, gait=synthetic.planned_gait_message(run))
    summary = analysis.analyse(analysis.load_run(directory))
    return run, summary, analysis.write_outputs(summary, directory.parent / "analysis")


def test_each_robot_is_analysed_with_the_names_and_lengths_of_its_gait(walked):
    run, summary, _ = walked
    amber = run.robot == "amber3m"
    assert summary["robot"] == run.robot
    assert summary["layout"]["names_from"] == "/hzd_planner/gait topic"
    assert summary["layout"]["legs"] == ({"right": ["q_hipR", "q_kneeR"], "left": ["q_hipL", "q_kneeL"]} if amber else
                                         {"right": ["right_hip_sagittal", "right_knee"],
                                          "left": ["left_hip_sagittal", "left_knee"]})
    assert (summary["leg_lengths"]["thigh"], summary["leg_lengths"]["shin"]) == (run.thigh, run.shin)
    assert summary["phase_from"] == ("gait phase_coefficients" if amber
                                     else "hip position over the stance ankle (leg kinematics)")
    assert np.allclose(impacts_from_start(summary), run.impact_times, atol=1.5e-3)
    assert np.allclose(summary["step_durations"], run.step_durations, atol=2e-3)
    assert summary["planned_step_duration"] == pytest.approx(run.first_step_duration)
    assert list(summary["tracking"]) == list(run.actuated)
    for amplitude, name in zip(run.error_amplitude, run.actuated, strict=True):
        assert summary["tracking"][name]["rms"] == pytest.approx(amplitude / np.sqrt(2), rel=0.01), name


def test_the_planned_orbit_lies_on_the_measured_steps(walked):
    """The planned step is the run's first step, and every step of the run has its shape: the orbit
    spans the measured phase range and the measured mean is on it (to the 5 % step-length jitter)."""
    run, summary, _ = walked
    orbit, portrait = summary["planned_orbit"], summary["phase_portrait"]
    assert orbit["p_min"] == pytest.approx(summary["phase"]["p_min"], abs=2e-3)
    assert orbit["p_max"] == pytest.approx(summary["phase"]["p_max"], abs=2e-3)
    assert portrait["steps"] == len(run.impact_times) - 1
    assert portrait["planned_rms_p"] < 2e-3                       # m, over a 0.38 m range
    assert portrait["planned_rms_dp"] < 0.05 * orbit["dp_max"]


def test_the_phase_portrait_draws_the_planned_orbit(walked):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    _, summary, _ = walked
    fig = report.phase_portrait_figure(plt, summary, analysis.AnalysisOptions())
    lines = {line.get_label(): line for line in fig.axes[0].get_lines()}
    _, planned_p, planned_dp = summary["_arrays"]["planned"]
    assert np.array_equal(lines["planned orbit (gait)"].get_xdata(), planned_p)
    assert np.array_equal(lines["planned orbit (gait)"].get_ydata(), planned_dp)
    assert f"mean of {summary['phase_portrait']['steps']} steps" in lines
    plt.close(fig)


def test_the_step_chart_has_the_planned_duration_integer_ticks_and_a_clear_title(walked):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    run, summary, _ = walked
    fig = report.steps_figure(plt, summary, analysis.AnalysisOptions())
    fig.canvas.draw()
    ax = fig.axes[0]
    assert [line.get_label() for line in ax.get_lines() if np.allclose(line.get_ydata(), run.first_step_duration)] \
        == [f"planned {run.first_step_duration:.3f} s"]
    assert np.allclose([bar.get_height() for bar in ax.patches], summary["step_durations"])
    low, high = ax.get_xlim()
    ticks = [tick for tick in ax.get_xticks() if low <= tick <= high]
    assert len(ticks) >= 2 and all(float(tick).is_integer() for tick in ticks), ticks
    assert ax.get_title() == f"{run.robot}: step durations (impacts from stance-leg switches in the state)"
    plt.close(fig)


def test_the_report_is_one_file_that_embeds_every_figure_and_the_tables(walked):
    run, summary, files = walked
    text = files["report.html"].read_text()
    embedded = [base64.b64decode(data) for data in re.findall(r'src="data:image/png;base64,([A-Za-z0-9+/=]+)"', text)]
    assert sorted(embedded) == sorted(files[name].read_bytes() for name in FIGURES)
    assert re.findall(r'(?:src|href)="([^"]*)"', text) == [f"data:image/png;base64,{base64.b64encode(data).decode()}"
                                                           for data in embedded]   # nothing loaded from elsewhere
    assert f"<h1>Walking analysis: {run.robot}</h1>" in text
    assert f"<td>{summary['steps']} between {len(summary['impact_times'])} impacts" in text
    for name in run.actuated:                                     # one row per joint, tracking and torque
        rms = summary["tracking"][name]["rms"] * 1e3
        assert f'<tr><td>{name}</td><td class="number">{rms:.3f}</td>' in text


def test_an_exoskeleton_bag_without_a_gait_takes_its_names_from_the_installed_model(tmp_path):
    run = synthetic.make_run(duration=2.5, seed=5, robot="atalante")
    write_run_bag(tmp_path / "exo", run)
    summary = analysis.analyse(analysis.load_run(tmp_path / "exo"))
    assert summary["layout"]["names_from"].endswith("atalante.yaml")
    assert summary["layout"]["hip_lateral"]["left"] == ["left_hip_frontal", "left_hip_transverse"]
    assert summary["leg_lengths"]["thigh"] == pytest.approx(0.415)
    assert np.allclose(impacts_from_start(summary), run.impact_times, atol=1.5e-3)
    assert "planned_orbit" not in summary and "planned_step_duration" not in summary


def test_the_controllers_step_counter_gives_the_impacts(tmp_path):
    run = synthetic.make_run(duration=3.0, seed=8)
    write_run_bag(tmp_path / "bag", run, step_counts=True)
    summary = analysis.analyse(analysis.load_run(tmp_path / "bag"))
    assert summary["impact_source"] == "/controller/step_count"
    assert np.allclose(impacts_from_start(summary), run.impact_times, atol=2.5e-3)   # received 1 ms late


def test_the_summary_reports_the_walk_before_the_shutdown(tmp_path):
    run = synthetic.make_run(duration=2.0, seed=6)
    write_run_bag(tmp_path / "bag", run, shutdown_at=1.5)
    loaded = analysis.load_run(tmp_path / "bag")
    assert analysis.analyse(loaded)["diagnostics_last"]["controller"]["mode"] == "damping"   # the bag's last
    summary = analysis.analyse(loaded, analysis.AnalysisOptions(walk_end=BASE_NS * 1e-9 + 1.5))
    assert summary["diagnostics_last"]["controller"]["mode"] == "walking"
    assert summary["diagnostics_after_walk_end"] == [{"controller": "damping: stale state"}]
    text = report.summary_text(summary)
    assert "diagnostics at the end of the walk, controller: walking (mode=walking, steps=2)" in text
    assert "damping" not in text


def test_cli_writes_the_report_with_notes_and_the_shutdown(tmp_path, capsys):
    write_run_bag(tmp_path / "bag", synthetic.make_run(duration=1.5, seed=7), shutdown_at=1.0)
    assert analysis.main([str(tmp_path / "bag"), "-o", str(tmp_path / "out"), "--walk-end",
                          f"{BASE_NS * 1e-9 + 1.0:.6f}", "--note", "outcome=walked"]) == 0
    assert f"report: {tmp_path / 'out' / 'report.html'}" in capsys.readouterr().out
    text = (tmp_path / "out" / "report.html").read_text()
    assert "<tr><th>outcome</th><td>walked</td></tr>" in text
    assert "<tr><th>diagnostics during shutdown</th><td>controller: damping: stale state</td></tr>" in text


def test_names_that_are_not_in_the_state_say_what_to_pass(tmp_path, capsys):
    write_run_bag(tmp_path / "bag", synthetic.make_run(duration=1.0, seed=9))
    assert analysis.main([str(tmp_path / "bag"), "--legs", "hip_r,knee_r,hip_l,knee_l"]) == 2
    error = capsys.readouterr().err
    assert "has no ['hip_r', 'knee_r', 'hip_l', 'knee_l']" in error and "--legs HIP_R,KNEE_R,HIP_L,KNEE_L" in error
    with pytest.raises(SystemExit):
        analysis.main([str(tmp_path / "bag"), "--legs", "only,two"])
    assert "--legs takes HIP_R,KNEE_R,HIP_L,KNEE_L (4 names)" in capsys.readouterr().err
    with pytest.raises(ValueError, match="cannot tell the right leg's sagittal hip and knee"):
        analysis.leg_joints(["x", "z", "pitch", "a1", "a2", "b1", "b2"])
