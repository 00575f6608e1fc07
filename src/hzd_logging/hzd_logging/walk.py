"""What the walking analysis (hzd_logging.analysis) and its outputs (hzd_logging.report) share: the
analysis options, the label of impacts found in the data, and the per-step phase band both the
statistics and the phase portrait are made of."""

from __future__ import annotations

import dataclasses

import numpy as np

IMPACTS_FROM_DATA = "data: stance-leg switches and phase resets"


@dataclasses.dataclass(frozen=True)
class AnalysisOptions:
    state_topic: str = "/controller/state"
    command_topic: str = "/controller/command"
    diagnostics_topic: str = "/diagnostics"
    events_topic: str = "/controller/events"
    steps_topic: str = "/controller/step_count"   # the controller's step counter: an impact per increment
    cmd_vel_topic: str = "/cmd_vel"               # geometry_msgs/Twist speed commands (linear.x, m/s)
    gait_topic: str | None = None        # None: any topic of type hzd_interfaces/msg/Gait
    gait_file: str | None = None         # a gait YAML file, used instead of a gait recorded in the bag
    model_file: str | None = None        # robot YAML (default: the gait's model, else the one named like the state)
    pitch: str | None = None             # None: the coordinate named "pitch"
    legs: tuple | None = None            # ((hip, knee) of right, (hip, knee) of left); None: from the names
    stance_margin: float = 0.002         # m: the other foot must be this much lower to switch stance
    min_step_duration: float = 0.15      # s: impacts closer than this are one impact
    reset_fraction: float = 0.5          # a drop of p by this fraction of its range in one sample is a reset
    phase_samples: int = 101
    walk_end: float | None = None        # s since 1970: when the walk ended (diagnostics after it are shutdown)
    notes: tuple = ()                    # (name, text) pairs shown first in the report (the demo's outcome)


DEFAULT_OPTIONS = AnalysisOptions()


def phase_band(t, p, dp, steps, samples: int):
    """Per step p(tau), dp(tau) on a normalised time grid; mean and std over steps."""
    grid = np.linspace(0.0, 1.0, samples)
    curves_p, curves_dp = [], []
    for start, end in steps:
        inside = (t >= start) & (t < end)
        if inside.sum() < 3:
            continue
        tau = (t[inside] - start) / (end - start)
        curves_p.append(np.interp(grid, tau, p[inside]))
        curves_dp.append(np.interp(grid, tau, dp[inside]))
    if not curves_p:
        return grid, None, None, None, None
    curves_p, curves_dp = np.array(curves_p), np.array(curves_dp)
    return grid, curves_p, curves_dp, curves_p.mean(axis=0), (curves_dp.mean(axis=0), curves_dp.std(axis=0))
