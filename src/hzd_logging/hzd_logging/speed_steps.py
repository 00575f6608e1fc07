"""Speed per step: the commanded forward speed against the measured mean forward speed of every step.

Everything here is counted in footstrikes, the controller's step count: a step is named by the count at
its end (step k runs from footstrike k-1 to footstrike k), a speed command by the count in force when it
arrived. That is what a bag holds (``/controller/step_count``, ``/cmd_vel``, the state) and what a live
watcher of the controller's ``/diagnostics`` sees, so the demo and ``hzd-analyze`` share these functions.

A command that arrives during step c+1 (count c) cannot change that step: the controller takes the gait
for it at footstrike c+1 at the earliest, so the first step begun under it is c+2. A command's steps are
the steps begun while it was in force, and "steps to settle" counts them from the first one.
"""

from __future__ import annotations

import json
from collections.abc import Iterable

import numpy as np

SETTLE_TOLERANCE = 0.05     # relative: a step within 5 % of the command is on speed
LAST_STEPS = 3              # the steps whose mean speed a command's row reports
SAME_SPEED = 5e-4           # m/s: the controller's diagnostics give speeds to 0.1 mm/s


def step_speeds(stamp: np.ndarray, x: np.ndarray, counts: np.ndarray, times: np.ndarray) -> dict[int, float]:
    """Mean forward speed (m/s) of every step between two consecutive footstrikes, by the count at its end:
    the forward position ``x`` (sampled at ``stamp``) at each footstrike, over the time between them."""
    counts, times = np.asarray(counts, dtype=int), np.asarray(times, dtype=float)
    at_strikes = np.interp(times, stamp, x)
    speeds = {}
    for k in range(1, len(counts)):
        if counts[k] == counts[k - 1] + 1 and times[k] > times[k - 1]:
            speeds[int(counts[k])] = float((at_strikes[k] - at_strikes[k - 1]) / (times[k] - times[k - 1]))
    return speeds


def command_changes(commands: list[tuple[int, float]]) -> list[tuple[int, float]]:
    """(count at arrival, speed) of each command that changed the speed (:func:`change_indices`)."""
    return [(int(commands[i][0]), float(commands[i][1])) for i in change_indices([speed for _, speed in commands])]


def change_indices(speeds: Iterable[float]) -> list[int]:
    """Which commands changed the speed: a command repeated (cmd_vel is usually sent over and over) is the
    same command."""
    indices: list[int] = []
    last = None
    for index, speed in enumerate(speeds):
        if last is None or abs(speed - last) > SAME_SPEED:
            indices.append(index)
            last = speed
    return indices


def commanded_for(step: int, changes: list[tuple[int, float]]) -> float | None:
    """The speed commanded when step ``step`` began (None before the first command)."""
    speed = None
    for count, value in changes:
        if count <= step - 2:
            speed = value
    return speed


def take_overs(diagnostics: Iterable[dict]) -> list[tuple[int, float]]:
    """(footstrike, speed) of every gait for another speed that took over, in order, from the controller's
    diagnostics values (``speed_gait_step``, ``speed_gait``: the speed the gait was asked for). A take-over
    of a gait for the same speed (the controller's step-to-step correction from the measured speed) is
    not a switch."""
    seen: list[tuple[int, float]] = []
    for values in diagnostics:
        step, speed = values.get("speed_gait_step"), values.get("speed_gait")
        if step and speed and (not seen or abs(seen[-1][1] - float(speed)) > SAME_SPEED):
            seen.append((int(step), float(speed)))
    return seen


def controller_history(diagnostics: Iterable[dict]) -> dict[int, float]:
    """The controller's own measured speed by step, over every diagnostics message (``speed_step_history``:
    JSON [[count at the step's end, speed], ...], the latest steps only in each message)."""
    speeds: dict[int, float] = {}
    for values in diagnostics:
        try:
            history = json.loads(values.get("speed_step_history") or "[]")
        except ValueError:
            continue
        speeds.update({int(step): float(speed) for step, speed in history})
    return speeds


def speed_range(diagnostics: Iterable[dict]) -> tuple[float, float] | None:
    """The speed library's range (m/s) as the controller reports it; None while cmd_vel is disabled."""
    for values in diagnostics:
        if values.get("speed_range_low") and values.get("speed_range_high"):
            return float(values["speed_range_low"]), float(values["speed_range_high"])
    return None


def segments(changes: list[tuple[int, float]], speeds: dict[int, float], overs: list[tuple[int, float]], *,
             limits: tuple[float, float] | None = None, tolerance: float = SETTLE_TOLERANCE,
             last: int = LAST_STEPS) -> list[dict]:
    """One row per commanded speed: when it arrived, at which footstrikes the first gait towards it and its
    own gait took over, the steps begun under it and how many it took to settle within ``tolerance``, and
    the mean speed of its last ``last`` steps. ``limits``: the range the controller clamps commands to."""
    rows = []
    for index, (count, speed) in enumerate(changes):
        target = float(np.clip(speed, *limits)) if limits else speed
        following = changes[index + 1][0] if index + 1 < len(changes) else None
        end = following + 1 if following is not None else max(speeds, default=count)
        steps = [k for k in sorted(speeds) if count + 2 <= k <= end]
        # a take-over after the next command arrived is the next command's
        after = [(step, value) for step, value in overs if count < step and (following is None or step <= following)]
        reached = next((step for step, value in after if abs(value - target) <= SAME_SPEED), None)
        measured = [speeds[k] for k in steps]
        tail = measured[-last:]
        rows.append({
            "speed": speed, "target": target, "command_step": count,
            "first_take_over": after[0][0] if after else None,
            "reached_step": reached, "steps": steps, "measured": measured,
            "settle_steps": settle_steps(measured, target, tolerance),
            "last_mean": float(np.mean(tail)) if tail else None,
            "last_error": float(np.mean(tail) / target - 1.0) if tail else None,
        })
    return rows


def settle_steps(measured: list[float], target: float, tolerance: float = SETTLE_TOLERANCE) -> int | None:
    """How many steps until every step from there on is within ``tolerance`` of ``target`` (1: all of them);
    None when the last one is not."""
    settled = None
    for k in range(len(measured), 0, -1):
        if abs(measured[k - 1] / target - 1.0) > tolerance:
            break
        settled = k
    return settled


def describe(row: dict) -> str:
    """One line on a commanded speed."""
    first, reached = row["first_take_over"], row["reached_step"]
    took = (f"its gait took over at footstrike {reached}" if reached is not None
            else "its gait did not take over")
    if first is not None and first != reached:
        took = f"first gait towards it at footstrike {first}, {took}"
    clamped = f" (clamped to {row['target']:.3f})" if abs(row["target"] - row["speed"]) > SAME_SPEED else ""
    settle = (f"within {SETTLE_TOLERANCE:.0%} from its step {row['settle_steps']} of {len(row['steps'])}"
              if row["settle_steps"] is not None else f"not within {SETTLE_TOLERANCE:.0%} at its last step")
    last = (f"; last {min(LAST_STEPS, len(row['steps']))} steps {row['last_mean']:.3f} m/s "
            f"({row['last_error']:+.1%})" if row["last_mean"] is not None else "; no step measured")
    return f"{row['speed']:.3f} m/s{clamped} at footstrike {row['command_step']}: {took}; {settle}{last}"


def agreement(ours: dict[int, float], theirs: dict[int, float]) -> dict:
    """How far two per-step speed series are apart on the steps both have (m/s)."""
    common = sorted(set(ours) & set(theirs))
    if not common:
        return {"steps": 0}
    differences = np.abs([ours[k] - theirs[k] for k in common])
    return {"steps": len(common), "max_abs_diff": float(differences.max()),
            "median_abs_diff": float(np.median(differences))}
