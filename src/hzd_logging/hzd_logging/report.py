"""The analysis's outputs: PNG plots, the self-contained HTML report, summary.txt and summary.json.

``write_outputs(analyse(load_run(bag)), folder)`` (hzd_logging.analysis) writes them all; the report
embeds every figure as a base64 PNG, so it is one file to open, copy or attach.
"""

from __future__ import annotations

import base64
import html
import json
import re
from pathlib import Path

import numpy as np

from hzd_logging import speed_steps
from hzd_logging.walk import IMPACTS_FROM_DATA, AnalysisOptions, phase_band

FIGURES = {   # file -> (report heading, what it shows)
    "phase_portrait.png": ("Phase portrait", "Measured steps (grey), their mean and 1-sigma band, and the "
                                             "gait's planned orbit (dashed)."),
    "steps.png": ("Step durations", "Time between consecutive impacts, with the gait's planned step duration."),
    "tracking_errors.png": ("Tracking errors", "Measured minus commanded joint position; vertical lines are impacts."),
    "torques.png": ("Torques", "Commanded joint torques, and the integral of their squared sum over each step."),
    "loop_period.png": ("Loop period", "Period between consecutive state stamps (log scale)."),
    "speed_per_step.png": ("Speed per step", "Commanded forward speed (cmd_vel, step line), the measured mean "
                                             "forward speed of every step from the recorded state (markers), and "
                                             "the footstrikes at which a speed gait took over (dashed)."),
}


def write_outputs(summary: dict, output_dir, options: AnalysisOptions | None = None) -> dict[str, Path]:
    """Every figure (PNG), summary.json, summary.txt and report.html into ``output_dir``; name -> path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    options = options or AnalysisOptions()
    output = Path(output_dir)
    output.mkdir(parents=True, exist_ok=True)
    files = {}
    figures = [("phase_portrait.png", phase_portrait_figure), ("steps.png", steps_figure),
               ("tracking_errors.png", tracking_figure), ("torques.png", torques_figure),
               ("loop_period.png", loop_period_figure), ("speed_per_step.png", speed_figure)]
    for name, draw in figures:
        fig = draw(plt, summary, options)
        if fig is None:          # nothing to draw (no command topic: no tracking errors, no torques)
            continue
        fig.tight_layout()
        fig.savefig(output / name, dpi=110)
        plt.close(fig)
        files[name] = output / name

    plain = {k: v for k, v in summary.items() if not k.startswith("_")}
    (output / "summary.json").write_text(json.dumps(plain, indent=2))
    (output / "summary.txt").write_text(summary_text(plain))
    files["summary.json"] = output / "summary.json"
    files["summary.txt"] = output / "summary.txt"
    files["report.html"] = write_report(plain, {name: path for name, path in files.items() if name in FIGURES},
                                        output / "report.html")
    return files


def _integer_steps(ax) -> None:
    from matplotlib.ticker import MaxNLocator

    ax.set_xlabel("step")
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))


def _mark_impacts(ax, summary: dict) -> None:
    t0 = summary["time_span"][0]
    for impact in summary["_arrays"]["impacts"]:
        ax.axvline(impact - t0, color="k", lw=0.5, alpha=0.4)


def phase_portrait_figure(plt, summary: dict, options: AnalysisOptions):
    """Measured steps, their mean and 1-sigma band, and the gait's planned orbit."""
    arrays = summary["_arrays"]
    fig, ax = plt.subplots(figsize=(6.5, 5))
    _, curves_p, curves_dp, mean_p, band = phase_band(arrays["t"], arrays["p"], arrays["dp"], summary["_steps"],
                                                      options.phase_samples)
    if curves_p is not None:
        for k, (cp, cdp) in enumerate(zip(curves_p, curves_dp, strict=True)):
            ax.plot(cp, cdp, color="0.7", lw=0.7, label="measured steps" if k == 0 else None)
        mean_dp, std_dp = band
        ax.fill_between(mean_p, mean_dp - std_dp, mean_dp + std_dp, color="C0", alpha=0.3, label="mean ± 1σ")
        ax.plot(mean_p, mean_dp, color="C0", lw=2, label=f"mean of {len(curves_p)} steps")
    else:
        ax.plot(arrays["p"], arrays["dp"], color="C0", lw=0.7, label="all samples (no complete step)")
    if arrays.get("planned") is not None:
        _, planned_p, planned_dp = arrays["planned"]
        ax.plot(planned_p, planned_dp, color="C3", lw=2, ls="--", label="planned orbit (gait)")
        ax.plot(planned_p[[0, -1]], planned_dp[[0, -1]], "o", color="C3", ms=4)
    from_gait = summary["phase_from"] == "gait phase_coefficients"
    ax.set_xlabel("phase variable θ = c·q of the gait [m]" if from_gait else f"{summary['phase_from']} p [m]")
    ax.set_ylabel("dθ/dt [m/s]" if from_gait else "dp/dt [m/s]")
    ax.set_title(f"{summary.get('robot', '')}: zero-dynamics phase portrait "
                 f"({summary['phase_portrait']['steps']} steps)")
    ax.legend(fontsize=8)
    return fig


def steps_figure(plt, summary: dict, options: AnalysisOptions):
    """Step durations (bars, integer step numbers) and the planned step duration (line)."""
    fig, ax = plt.subplots(figsize=(6.5, 3.8))
    durations = summary["step_durations"]
    ax.bar(np.arange(1, len(durations) + 1), durations, label="measured")
    planned = summary.get("planned_step_duration")
    if planned:
        ax.axhline(planned, color="C3", ls="--", lw=1.5, label=f"planned {planned:.3f} s")
    _integer_steps(ax)
    ax.set_ylim(0, 1.3 * max([*durations, planned or 0.0, 1e-3]))
    ax.set_ylabel("duration [s]")
    source = {IMPACTS_FROM_DATA: "impacts from stance-leg switches in the state",
              options.steps_topic: f"impacts counted by the controller, {options.steps_topic}"}.get(
        summary["impact_source"], f"impacts from {summary['impact_source']}")
    ax.set_title(f"{summary.get('robot', '')}: step durations ({source})", fontsize=10)
    ax.legend(fontsize=8, loc="upper right", ncol=2)
    return fig


def tracking_figure(plt, summary: dict, options: AnalysisOptions):
    """Measured minus commanded position of each joint; two columns (right, left leg) past 6 joints."""
    errors = summary["_arrays"].get("errors")
    if not errors:
        return None
    t0, names = summary["time_span"][0], list(errors)
    columns = 1 if len(names) <= 6 else 2
    rows = -(-len(names) // columns)
    fig, axes = plt.subplots(rows, columns, figsize=(8 * columns, 1.6 * rows + 0.8), sharex=True, squeeze=False)
    cells = axes.T.ravel()          # column by column: the right leg's joints, then the left leg's
    for ax, name in zip(cells, names, strict=False):
        te, error = errors[name]
        ax.plot(te - t0, error * 1e3, lw=0.8)
        ax.set_ylabel(f"{name}\n[mrad]", fontsize=8)
        _mark_impacts(ax, summary)
    for ax in cells[len(names):]:
        ax.set_visible(False)
    for ax in axes[-1]:
        ax.set_xlabel("time [s]")
    fig.suptitle(f"{summary.get('robot', '')}: tracking error (measured - commanded position)")
    return fig


def torques_figure(plt, summary: dict, options: AnalysisOptions):
    """Commanded torques over time, and the squared torque integrated over each step."""
    if summary["_arrays"].get("torque") is None:
        return None
    tc, u, _ = summary["_arrays"]["torque"]
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(8, 6.5))
    for j, name in enumerate(summary["torque"]["joints"]):
        ax1.plot(tc - summary["time_span"][0], u[:, j], lw=0.8, label=name)
    _mark_impacts(ax1, summary)
    ax1.set_xlabel("time [s]")
    ax1.set_ylabel("torque [N m]")
    ax1.set_title(f"{summary.get('robot', '')}: commanded joint torques")
    ax1.legend(ncol=4, fontsize=7)
    per_step = summary["torque"]["squared_sum_integral_per_step"]
    ax2.bar(np.arange(1, len(per_step) + 1), per_step)
    _integer_steps(ax2)
    ax2.set_ylabel("∫ Σ u² dt [N² m² s]")
    ax2.set_title("Squared torque integrated over each step")
    return fig


def loop_period_figure(plt, summary: dict, options: AnalysisOptions):
    """Histogram of the state stamps' period."""
    fig, ax = plt.subplots(figsize=(6.5, 3.8))
    periods = np.diff(summary["_arrays"]["t"]) * 1e3
    periods = periods[np.isfinite(periods)]
    # equal periods (a short run with exact stamps) leave no range to split: widen it by 1 us each side
    span = (periods.min() - 1e-3, periods.max() + 1e-3) if periods.size else None
    ax.hist(periods, bins=100, range=span, log=True)
    ax.set_xlabel("state stamp period [ms]")
    ax.set_ylabel("count")
    ax.set_title(f"{summary.get('robot', '')}: control loop period (state stamps)")
    return fig


def speed_figure(plt, summary: dict, options: AnalysisOptions):
    """Commanded speed (step line) and measured speed per step (markers, at the middle of each step) over
    footstrikes, with the footstrikes at which a speed gait took over; None without cmd_vel messages."""
    speed = summary.get("speed")
    if not speed or not speed.get("steps"):
        return None
    fig, ax = plt.subplots(figsize=(8, 4.2))
    commands, end = speed["commands"], max(speed["last_footstrike"], speed["steps"][-1]["step"])
    if commands:
        x = [command["position"] for command in commands] + [end]
        y = [command["speed"] for command in commands]
        ax.step(x, y + y[-1:], where="post", color="C3", lw=1.8, label="commanded (cmd_vel)")
    if speed.get("limits"):
        ax.axhspan(*speed["limits"], color="C2", alpha=0.07, label="speed library's range (commands clamped to it)")
    steps = speed["steps"]
    ax.plot([step["step"] - 0.5 for step in steps], [step["measured"] for step in steps], color="C0", lw=0.6,
            alpha=0.6)
    for style, color, label in (("o", "C0", f"measured, within {speed['tolerance']:.0%}"),
                                ("x", "C0", "measured, off by more"), (".", "0.5", "measured, before any command")):
        chosen = [(step["step"] - 0.5, step["measured"]) for step in steps if _speed_class(step, speed) == label]
        if chosen:
            ax.plot(*zip(*chosen, strict=True), style, color=color, ms=5, label=label)
    for k, over in enumerate(speed["take_overs"]):
        ax.axvline(over["step"], color="0.4", ls="--", lw=0.8, label="speed gait took over" if k == 0 else None)
        ax.annotate(f"{over['speed']:.2f}", (over["step"], 1.0 + 0.045 * (k % 2)), xycoords=("data", "axes fraction"),
                    fontsize=7, ha="center", va="bottom", color="0.3")     # alternate heights: switches a step apart
    shown = [step["measured"] for step in steps] + [command["speed"] for command in commands]
    ax.set_ylim(min(shown) - 0.05, max(shown) + 0.05)     # the data, not all of the library's range
    _integer_steps(ax)
    ax.set_xlabel("footstrike (controller step count); step k ends at footstrike k")
    ax.set_ylabel("forward speed [m/s]")
    ax.set_title(f"{summary.get('robot', '')}: speed per step (measured from the recorded state)", fontsize=10,
                 pad=22)
    ax.legend(fontsize=7, loc="best")
    return fig


def _speed_class(step: dict, speed: dict) -> str:
    """Which of the figure's markers a step gets (its legend label)."""
    if step["error"] is None:
        return "measured, before any command"
    return f"measured, within {speed['tolerance']:.0%}" if abs(step["error"]) <= speed["tolerance"] else \
        "measured, off by more"


def speed_lines(speed: dict) -> list[str]:
    """The speed profile in a few lines: one per commanded speed, and the cross-check with the controller."""
    if "unavailable" in speed:
        return [f"speed per step: {speed['unavailable']}"]
    lines = [f"speed per step ({len(speed['steps'])} steps, footstrikes from {speed['footstrikes_from']}, "
             f"{speed['cmd_vel_messages']} cmd_vel messages):"]
    lines += [f"  {speed_steps.describe(row)}" for row in speed["segments"]]
    agreement = speed["controller_agreement"]
    if agreement.get("steps"):
        lines.append(f"  against the controller's own speed_step_history: {agreement['steps']} steps, "
                     f"max |difference| {agreement['max_abs_diff'] * 1e3:.2f} mm/s")
    return lines


def summary_text(summary: dict) -> str:
    lines = []
    if summary.get("robot"):
        legs = summary["layout"]["legs"]
        lines.append(f"robot: {summary['robot']} (legs {'/'.join(legs['right'])} and {'/'.join(legs['left'])}, "
                     f"thigh {summary['leg_lengths']['thigh']:.3f} m, shin {summary['leg_lengths']['shin']:.3f} m)")
    lines.append(f"state messages: {summary['bag_state_messages']} over "
                 f"{summary['time_span'][1] - summary['time_span'][0]:.3f} s")
    lines.append(f"impacts: {len(summary['impact_times'])} (from {summary['impact_source']}), "
                 f"steps: {summary['steps']}")
    if summary.get("step_durations"):
        planned = (f", planned {summary['planned_step_duration']:.4f} s" if summary.get("planned_step_duration")
                   else "")
        lines.append(f"step duration: mean {summary['step_duration_mean']:.4f} s, "
                     f"std {summary['step_duration_std']:.4f} s, "
                     f"min {min(summary['step_durations']):.4f}, max {max(summary['step_durations']):.4f}{planned}")
    lines.append(f"phase variable ({summary['phase_from']}): p in "
                 f"[{summary['phase']['p_min']:.4f}, {summary['phase']['p_max']:.4f}] m")
    portrait = summary.get("phase_portrait", {})
    if "planned_rms_p" in portrait:
        orbit = summary["planned_orbit"]
        lines.append(f"planned orbit: p in [{orbit['p_min']:.4f}, {orbit['p_max']:.4f}] m; measured mean - planned: "
                     f"rms {portrait['planned_rms_p'] * 1e3:.1f} mm in p, {portrait['planned_rms_dp']:.4f} m/s in dp")
    period = summary.get("loop_period", {})
    if period:
        lines.append(f"loop period: p50 {period['p50_ms']:.3f} ms, p99 {period['p99_ms']:.3f} ms, "
                     f"max {period['max_ms']:.3f} ms ({period['count']} periods)")
    for name, stats in summary.get("tracking", {}).items():
        lines.append(f"tracking {name}: rms {stats['rms'] * 1e3:.3f} mrad, max {stats['max_abs'] * 1e3:.3f} mrad")
    torque = summary.get("torque", {})
    if torque:
        lines.append("torque max |u|: " + ", ".join(f"{k} {v:.2f}" for k, v in torque["max_abs"].items()) + " N m")
        per_step = [f"{x:.2f}" for x in torque["squared_sum_integral_per_step"]]
        lines.append(f"integral of sum u^2 per step [N^2 m^2 s]: {', '.join(per_step)}")
    if "speed" in summary:
        lines += speed_lines(summary["speed"])
    when = "at the end of the walk" if "walk_end_from_start" in summary else "last"
    for name, values in summary.get("diagnostics_last", {}).items():
        lines.append(f"diagnostics {when}, {name}: {_diagnostics_brief(values)}")
    if "walk_end_from_start" in summary and "diagnostics_last" not in summary:
        lines.append("diagnostics: none before the walk ended")
    return "\n".join(lines) + "\n"


BRIEF_DIAGNOSTICS = ("mode", "reason", "steps", "stance_foot", "phase", "overruns")


def _diagnostics_brief(values: dict) -> str:
    """The status message and the keys a person reads first (all of them for another node's status)."""
    keys = [key for key in BRIEF_DIAGNOSTICS if key in values] or [key for key in values if key != "message"]
    brief = ", ".join(f"{key}={values[key]}" for key in keys if values[key] != "")
    return f"{values.get('message', '')} ({brief})" if brief else values.get("message", "")


# -------------------------------------------------------------------------------- HTML report
REPORT_STYLE = """
body { font-family: system-ui, sans-serif; margin: 2em auto; max-width: 70em; color: #222; }
table { border-collapse: collapse; margin: 0.5em 0 1.5em; }
th, td { border: 1px solid #ccc; padding: 0.25em 0.7em; text-align: left; vertical-align: top; }
th { background: #f3f3f3; } td.number { text-align: right; font-variant-numeric: tabular-nums; }
figure { margin: 1em 0 2em; } img { max-width: 100%; } figcaption { color: #555; }
"""


def write_report(summary: dict, figures: dict[str, Path], path) -> Path:
    """One self-contained HTML file: the summary tables and every figure embedded as a PNG data URI."""
    escape = html.escape
    robot = summary.get("robot", "")
    parts = [f"<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
             f"<title>Walking analysis: {escape(robot)}</title><style>{REPORT_STYLE}</style></head><body>",
             f"<h1>Walking analysis: {escape(robot)}</h1>",
             f"<p>Bag <code>{escape(summary.get('bag', ''))}</code>, written by hzd-analyze.</p>",
             "<h2>Summary</h2>", _html_table(["", ""], _summary_rows(summary), header=False)]
    joints = _joint_rows(summary)
    if joints:
        headings = ["joint", "tracking rms [mrad]", "tracking max [mrad]", "torque rms [N m]", "torque max |u| [N m]"]
        parts += ["<h2>Joints</h2>", _html_table(headings, joints)]
    parts += _speed_tables(summary.get("speed"))
    for name in [name for name in FIGURES if name in figures]:
        heading, caption = FIGURES[name]
        file = figures[name]
        data = base64.b64encode(Path(file).read_bytes()).decode("ascii")
        parts.append(f"<figure id=\"{escape(name)}\"><h2>{escape(heading)}</h2>"
                     f"<img alt=\"{escape(heading)}\" src=\"data:image/png;base64,{data}\">"
                     f"<figcaption>{escape(caption)}</figcaption></figure>")
    when = "at the end of the walk" if "walk_end_from_start" in summary else "last in the bag"
    for name, values in summary.get("diagnostics_last", {}).items():
        parts += [f"<h2>Diagnostics {when}: {escape(name)}</h2>",
                  _html_table(["key", "value"], [(key, value) for key, value in values.items()])]
    parts.append("</body></html>\n")
    Path(path).write_text("\n".join(parts), encoding="utf-8")
    return Path(path)


def _summary_rows(summary: dict) -> list[tuple[str, str]]:
    rows = [(name, text) for name, text in summary.get("notes", [])]
    rows += [("robot", summary.get("robot", "")),
            ("state messages", f"{summary['bag_state_messages']} over "
                               f"{summary['time_span'][1] - summary['time_span'][0]:.3f} s"),
            ("steps", f"{summary['steps']} between {len(summary['impact_times'])} impacts "
                      f"(from {summary['impact_source']})")]
    if summary.get("step_durations"):
        planned = summary.get("planned_step_duration")
        rows.append(("step duration", f"mean {summary['step_duration_mean']:.4f} s, std "
                                      f"{summary['step_duration_std']:.4f} s"
                                      + (f"; planned {planned:.4f} s" if planned else "")))
    rows.append(("phase variable", f"{summary['phase_from']}: p in [{summary['phase']['p_min']:.4f}, "
                                   f"{summary['phase']['p_max']:.4f}] m"))
    portrait = summary.get("phase_portrait", {})
    if "planned_rms_p" in portrait:
        rows.append(("measured mean orbit - planned", f"rms {portrait['planned_rms_p'] * 1e3:.1f} mm in p, "
                                                      f"{portrait['planned_rms_dp']:.4f} m/s in dp"))
    if "gait" in summary:
        rows.append(("gait", f"{summary['gait']['source']} ({summary['gait']['phase_type']} phase)"))
    period = summary.get("loop_period", {})
    if period:
        rows.append(("loop period", f"p50 {period['p50_ms']:.3f} ms, p99 {period['p99_ms']:.3f} ms, "
                                    f"max {period['max_ms']:.3f} ms"))
    legs = summary.get("layout", {}).get("legs")
    if legs:
        rows.append(("legs", f"right {' / '.join(legs['right'])}, left {' / '.join(legs['left'])} "
                             f"(names from {summary['layout']['names_from']})"))
    lengths = summary["leg_lengths"]
    rows.append(("leg lengths", f"thigh {lengths['thigh']:.4f} m, shin {lengths['shin']:.4f} m "
                                f"(from {lengths['from']})"))
    when = "at the end of the walk" if "walk_end_from_start" in summary else "last in the bag"
    for name, values in summary.get("diagnostics_last", {}).items():
        rows.append((f"diagnostics {when}", f"{name}: {_diagnostics_brief(values)}"))
    shutdown = summary.get("diagnostics_after_walk_end")
    if shutdown:
        rows.append(("diagnostics during shutdown", "; ".join(
            ", ".join(f"{name}: {message}" for name, message in change.items()) for change in shutdown)))
    return rows


def _speed_tables(speed: dict | None) -> list[str]:
    """The speed profile's tables: one row per commanded speed, one per step."""
    if not speed:
        return []
    if "unavailable" in speed:
        return ["<h2>Speed per step</h2>", f"<p>{html.escape(speed['unavailable'])}</p>"]

    def number(value, form=".3f"):
        return "" if value is None else format(value, form)

    commands = [(number(row["speed"]), number(row["target"]), row["command_step"], number(row["first_take_over"], "d"),
                 number(row["reached_step"], "d"), len(row["steps"]), number(row["settle_steps"], "d"),
                 number(row["last_mean"]), number(row["last_error"] and row["last_error"] * 100, "+.1f"))
                for row in speed["segments"]]
    steps = [(step["step"], number(step["commanded"]), number(step["measured"]),
              number(step["error"] and step["error"] * 100, "+.1f")) for step in speed["steps"]]
    tolerance = f"{speed['tolerance']:.0%}"
    agreement = speed["controller_agreement"]
    source = html.escape(speed["footstrikes_from"])
    cross_check = (f"<p>Measured from the recorded state at the footstrikes of {source}; "
                   f"against the controller's own figure (speed_step_history): {agreement['steps']} steps, max "
                   f"|difference| {agreement['max_abs_diff'] * 1e3:.2f} mm/s.</p>" if agreement.get("steps") else "")
    return ["<h2>Speed per commanded speed</h2>", cross_check, _html_table(
                ["commanded [m/s]", "clamped to [m/s]", "arrived at footstrike", "first gait towards it at",
                 "its gait at", "steps begun under it", f"steps to settle within {tolerance}",
                 f"last {speed_steps.LAST_STEPS} steps [m/s]", "their error [%]"], commands),
            "<h2>Speed per step</h2>",
            _html_table(["step (footstrike at its end)", "commanded at its start [m/s]", "measured [m/s]", "error [%]"],
                        steps)]


def _joint_rows(summary: dict) -> list[tuple]:
    tracking, torque = summary.get("tracking", {}), summary.get("torque", {})
    names = list(tracking) + [name for name in torque.get("joints", []) if name not in tracking]

    def number(value, scale=1.0):
        return "" if value is None else f"{value * scale:.3f}"

    return [(name, number(tracking.get(name, {}).get("rms"), 1e3), number(tracking.get(name, {}).get("max_abs"), 1e3),
             number(torque.get("rms", {}).get(name)), number(torque.get("max_abs", {}).get(name))) for name in names]


def _html_table(headings, rows, *, header: bool = True) -> str:
    escape = html.escape
    head = "<tr>" + "".join(f"<th>{escape(h)}</th>" for h in headings) + "</tr>" if header else ""

    def cell(k, value):
        text = escape(str(value))
        if not header and k == 0:
            return f"<th>{text}</th>"
        numeric = re.fullmatch(r"-?[0-9.]+", str(value)) is not None
        return f"<td class=\"number\">{text}</td>" if numeric else f"<td>{text}</td>"

    body = "".join("<tr>" + "".join(cell(k, value) for k, value in enumerate(row)) + "</tr>" for row in rows)
    return f"<table>{head}{body}</table>"
