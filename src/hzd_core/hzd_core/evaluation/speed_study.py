"""Speed changes: do saltation-robust gait libraries keep the robot up through speed changes better than
torque-optimal ones?

:func:`walk_profile` is one closed-loop run (:func:`hzd_core.evaluation.evaluate_gait`: MuJoCo, the node's
``HzdController`` at 1 kHz) that walks a :class:`SpeedProfile` -- speeds commanded in turn, each held a number
of steps -- with a library of gaits over speed (:mod:`hzd_core.trajopt.speed_library`). At every footstrike
:class:`ProfileSteering` does what the controller node's ``_steer_speed`` does, with the same rules of
:mod:`hzd_core.gait_blend`: the command is clamped to the library (``SpeedCommand``), the schedule notes the
take-over of the gait requested before (``SpeedSchedule.observe``), and ``next_step`` -- the node's rule --
rate-limits the reference, corrects it with the node's step-to-step speed regulator (``SpeedRegulator``) and
gives the library's checked gait for it (the nearest entry when a blend is refused); it is requested for the
next footstrike (``HzdController.request_gait``). A :class:`Condition` says where: flat or
rough ground (seeded) and optionally one reality-gap axis of :mod:`.gap` (``GapEngine``, the same draws for
the same seed).

The outcome of a run: walked or fell, steps, each step's command, reference, gait speed and measured mean
speed (hip travel between footstrikes over the step's time, as the node measures it), and where it fell: in
the first ``window`` steps from the start (``start``), within ``window`` steps of the step where the
reference last changed (``switch``: a ramp of several steps is one long switch), or else (``steady``).

:func:`run_speed_study` is ``hzd-evaluate speed-study``: libraries of several weightings (built into the
out folder when missing, cached), every (library, profile, condition, seed) run once -- the same seed is the
same terrain and the same gap draw for every library, so runs are paired -- cached in ``speed_runs.jsonl``
(resumable) and run through :func:`.parallel.run_cells`; survival with Wilson intervals, McNemar's exact
test on the paired runs, falls near switches against steady walking per step walked in each, speed error;
``speed.json`` and ``speed.md``.
"""

from __future__ import annotations

import json
import math
import os
import platform
import time
from dataclasses import asdict, dataclass, field
from functools import lru_cache
from itertools import combinations
from pathlib import Path

import numpy as np

from hzd_core.control import GaitTracker
from hzd_core.evaluation.closed_loop import evaluate_gait
from hzd_core.evaluation.figures import COLORS, _pyplot
from hzd_core.evaluation.gap import AXES, GapEngine, _reason, axis_mismatch, wilson_interval
from hzd_core.evaluation.gap_groups import paired
from hzd_core.evaluation.parallel import run_cells
from hzd_core.evaluation.results import table_cell as _f
from hzd_core.gait_blend import (
    DEFAULT_MAX_CHANGE,
    DEFAULT_MAX_CORRECTION,
    SpeedCommand,
    SpeedGaits,
    SpeedRegulator,
    SpeedSchedule,
    gait_speed,
    next_step,
)
from hzd_core.progress import Progress
from hzd_core.trajopt import speed_library
from hzd_core.trajopt.gait_library import GaitLibrary

# The rate limit's and the regulator's defaults are gait_blend's, which the controller node's parameters take
# too; its speed_step_carry defaults to the robot's measured figure, speed_library.step_carry, as here.
WINDOW = 3                  # steps after a change of the reference (or the start) that count as "near" it
WIDE = 2                    # the report also counts "near" in WIDE x WINDOW steps (the speed settles in ~4)
SETTLED = 0.05              # a step's measured speed within this fraction of the command has settled
PHASES = ("start", "switch", "steady")
RUNS_FILE = "speed_runs.jsonl"
FIGURE = "speed_survival.png"


# ---------------------------------------------------------------------- what is walked, and where
@dataclass(frozen=True)
class SpeedProfile:
    """Speeds commanded in turn, each for ``hold`` steps, at most ``max_change`` m/s of reference per step."""

    name: str
    speeds: tuple[float, ...]
    hold: int
    max_change: float = DEFAULT_MAX_CHANGE

    def __post_init__(self):
        if not self.speeds or not all(math.isfinite(v) and v > 0 for v in self.speeds):
            raise ValueError(f"profile {self.name!r}: speeds must be positive numbers, got {self.speeds}")
        if self.hold < 1:
            raise ValueError(f"profile {self.name!r}: each speed must be held at least 1 step, got {self.hold}")
        if not (math.isfinite(self.max_change) and self.max_change > 0):
            raise ValueError(f"profile {self.name!r}: the rate limit must be positive, got {self.max_change}")

    @classmethod
    def parse(cls, text: str) -> SpeedProfile:
        """``NAME=V1,V2,...@HOLD[/MAX_CHANGE]`` (m/s, steps, m/s per step), e.g. ``mild=0.45,0.7,0.4@8``."""
        usage = f"bad profile {text!r}: expected NAME=V1,V2,...@HOLD[/MAX_CHANGE], e.g. mild=0.45,0.7,0.4@8"
        name, sep, rest = text.strip().partition("=")
        speeds, at, tail = rest.partition("@")
        hold, slash, change = tail.partition("/")
        if not sep or not at or not name.strip() or not speeds:
            raise ValueError(usage)
        try:
            values = tuple(float(v) for v in speeds.split(","))
            return cls(name.strip(), values, int(hold), float(change) if slash else DEFAULT_MAX_CHANGE)
        except ValueError as error:
            raise ValueError(f"{usage} ({error})") from None

    @property
    def spec(self) -> str:
        return f"{self.name}={','.join(f'{v:g}' for v in self.speeds)}@{self.hold}/{self.max_change:g}"

    @property
    def steps(self) -> int:
        return self.hold * len(self.speeds)

    def command_at(self, footstrikes: int) -> float:
        """The speed commanded once ``footstrikes`` steps are done."""
        return self.speeds[min(footstrikes // self.hold, len(self.speeds) - 1)]


# mild: the node's rate limit; harsh: larger jumps at 0.25 m/s a step; steady: the control, no switch at all
PROFILES = (SpeedProfile("mild", (0.45, 0.7, 0.4), 8),
            SpeedProfile("harsh", (0.35, 0.9, 0.4, 0.85), 8, max_change=0.25),
            SpeedProfile("steady", (0.55,), 24))


@dataclass(frozen=True)
class Condition:
    """Where a run walks: ``terrain`` (``flat``, ``rough:AMP``: seeded by the run's seed, ...) and optionally
    one reality-gap axis at one level (:data:`.gap.AXES`; the run's seed draws the robot)."""

    terrain: str = "flat"
    axis: str | None = None
    level: float = 0.0

    @classmethod
    def parse(cls, text: str) -> Condition:
        """``TERRAIN[+AXIS=LEVEL]``, e.g. ``flat``, ``rough:0.02``, ``flat+combined=2``, ``rough:0.01+inertial=0.3``."""
        terrain, plus, gap = text.strip().lower().partition("+")
        if not terrain:
            raise ValueError(f"bad condition {text!r}: expected TERRAIN[+AXIS=LEVEL], e.g. rough:0.02+inertial=0.3")
        if not plus:
            return cls(terrain)
        axis, sep, level = gap.partition("=")
        if not sep or axis not in AXES or axis == "protocol":
            raise ValueError(f"bad condition {text!r}: expected +AXIS=LEVEL with AXIS one of "
                             f"{[a for a in AXES if a != 'protocol']}")
        try:
            value = float(level)
        except ValueError:
            raise ValueError(f"bad condition {text!r}: the level {level!r} is not a number") from None
        axis_mismatch(axis, value)          # refuses a level the axis does not have (combined severities)
        return cls(terrain, axis, value)

    @property
    def spec(self) -> str:
        return self.terrain + (f"+{self.axis}={self.level:g}" if self.axis else "")

    @property
    def random(self) -> bool:
        """Whether the seed changes the run (rough ground, or a random gap axis)."""
        return self.terrain.startswith("rough") or (self.axis is not None and AXES[self.axis][1])


CONDITIONS = (Condition(), Condition("rough:0.015"), Condition("flat", "inertial", 0.3),
              Condition("flat", "combined", 2.0), Condition("rough:0.01", "combined", 1.0))


@dataclass(frozen=True)
class SteeringRules:
    """The speed-command parameters of the controller node (its defaults)."""

    def carry_for(self, robot: str) -> float:
        return speed_library.step_carry(robot) if self.carry is None else self.carry

    carry: float | None = None      # the regulator's step-to-step carry-over (0: no regulation; None: the robot's)
    max_correction: float = DEFAULT_MAX_CORRECTION

    def __post_init__(self):
        if self.carry is not None and not 0.0 <= self.carry < 1.0:
            raise ValueError(f"the regulator's carry must be in [0, 1), got {self.carry}")
        if not 0.0 <= self.max_correction <= 1.0:
            raise ValueError(f"the regulator's max correction must be in [0, 1] m/s, got {self.max_correction}")


# ---------------------------------------------------------------------- one run
class ProfileSteering:
    """The controller node's speed steering, called at the first tick and after every footstrike
    (``evaluate_gait(on_footstrike=...)``); keeps what each step walked and how fast it went."""

    def __init__(self, gaits: SpeedGaits, profile: SpeedProfile, rules: SteeringRules, first: float):
        self.gaits, self.profile = gaits, profile
        self.command = SpeedCommand(gaits.low, gaits.high)
        carry = rules.carry_for(gaits.gaits[0].robot)
        regulator = SpeedRegulator(carry, rules.max_correction, gaits.low, gaits.high) if carry > 0 else None
        self.schedule = SpeedSchedule(running=first, max_change=profile.max_change, regulator=regulator)
        self.steps: list[dict] = []         # per step: command, reference, gait speed, measured speed
        self.blend_errors = 0
        self._strike: tuple[float, float] | None = None     # (hip x, time) at the last footstrike

    def __call__(self, controller, state, now: float) -> None:
        footstrikes = controller.data.steps
        measured = self._measure(footstrikes, float(state.q[0]), now)
        self.command.offer(self.profile.command_at(footstrikes))
        schedule = self.schedule
        schedule.observe(footstrikes, controller.data.gait_switches, controller.pending_gait is not None)
        self.steps.append({"command": self.command.speed, "reference": schedule.running,
                           "gait": schedule.running_gait, "measured": None})
        chosen = next_step(schedule, self.gaits, self.command.speed, measured)
        if chosen is None:
            return
        self.blend_errors += bool(chosen.refused)
        controller.request_gait(GaitTracker.from_gait(chosen.gait))
        schedule.requested(chosen.step, controller.data.gait_switches)

    def _measure(self, footstrikes: int, x: float, now: float) -> tuple[int, float] | None:
        """(footstrikes, mean speed of the step that just ended), as the node measures it; None at the start."""
        previous, self._strike = self._strike, (x, now)
        if previous is None or now <= previous[1]:
            return None
        speed = (x - previous[0]) / (now - previous[1])
        self.steps[-1]["measured"] = round(speed, 5)
        return footstrikes, speed


def fall_phase(steps: list[dict], index: int, window: int = WINDOW) -> str:
    """Where step ``index`` lies: ``start``, ``switch`` or ``steady`` (see the module docstring)."""
    changes = [k for k in range(1, min(index, len(steps) - 1) + 1)
               if abs(steps[k]["reference"] - steps[k - 1]["reference"]) > 1e-9]
    if not changes:
        return "start" if index < window else "steady"
    return "switch" if index - changes[-1] < window else "steady"


@lru_cache(maxsize=8)
def load_library(path: str) -> SpeedGaits:
    """The library's checked gaits (polished once per process: a worker walks many runs of one library)."""
    robot = GaitLibrary.load(path).robot
    return SpeedGaits.from_gaits(speed_library.load_speed_gaits(robot, path))


def walk_profile(library: str, profile: SpeedProfile | str, condition: Condition | str = "flat", *, seed: int = 0,
                 rules: SteeringRules | None = None, safety: bool = False, window: int = WINDOW) -> dict:
    """One run of ``profile`` with the speed library file ``library`` under ``condition`` (see the module);
    a JSON-able record."""
    profile = SpeedProfile.parse(profile) if isinstance(profile, str) else profile
    condition = Condition.parse(condition) if isinstance(condition, str) else condition
    gaits = load_library(str(library))
    first = gaits.clamp(profile.speeds[0])
    steering = ProfileSteering(gaits, profile, rules or SteeringRules(), first)
    mismatch = axis_mismatch(condition.axis, condition.level) if condition.axis else None
    wrapper = None if mismatch is None or mismatch.is_zero else (lambda engine: GapEngine(engine, mismatch, seed))
    gait = gaits.gait_for(first)
    result = evaluate_gait(gait, terrain=condition.terrain, steps=profile.steps, engine="mujoco", seed=seed,
                           safety=safety, record_every=10, engine_wrapper=wrapper, on_footstrike=steering,
                           max_time=profile.steps * max(g.step_duration for g in gaits.gaits) * 3.0 + 2.0)
    steps = steering.steps[:result.steps + (0 if result.walked else 1)]    # the steps started
    fell_in = None if result.walked else len(steps) - 1
    return {"library": str(library), "profile": profile.spec, "condition": condition.spec, "seed": int(seed),
            "walked": bool(result.walked), "steps": int(result.steps), "failure": result.failure,
            "time_to_failure": result.time_to_failure,
            "fell_in": None if fell_in is None else fall_phase(steps, fell_in, window),
            "fell_at_step": fell_in, "blend_errors": steering.blend_errors,
            "per_step": [[_r(s["command"]), _r(s["reference"]), _r(s["gait"]), s["measured"]] for s in steps],
            "wall_s": round(result.wall_time, 3)}


def _r(value):
    return None if value is None else round(float(value), 5)


# ---------------------------------------------------------------------- statistics
def survival(runs: list[dict]) -> dict | None:
    """Walked / runs with the Wilson 95 % interval, mean steps."""
    if not runs:
        return None
    walked = sum(bool(r["walked"]) for r in runs)
    low, high = wilson_interval(walked, len(runs))
    return {"n": len(runs), "walked": walked, "survival": round(walked / len(runs), 4),
            "wilson_low": round(low, 3), "wilson_high": round(high, 3),
            "mean_steps": round(float(np.mean([r["steps"] for r in runs])), 2)}


def exposure(runs: list[dict], window: int = WINDOW) -> dict:
    """Per phase (start, switch, steady): steps started in it, falls in it, falls per 100 steps started."""
    out = {phase: {"steps": 0, "falls": 0} for phase in PHASES}
    for run in runs:
        steps = [_step(s) for s in run["per_step"]]
        for index in range(len(steps)):
            out[fall_phase(steps, index, window)]["steps"] += 1
        if run["fell_at_step"] is not None:
            out[fall_phase(steps, run["fell_at_step"], window)]["falls"] += 1
    for cell in out.values():
        cell["falls_per_100_steps"] = round(100.0 * cell["falls"] / cell["steps"], 3) if cell["steps"] else None
    return out


def _step(row) -> dict:
    return {"command": row[0], "reference": row[1], "gait": row[2], "measured": row[3]}


def speed_error(runs: list[dict], window: int = WINDOW) -> dict:
    """Measured minus commanded speed over the steady steps whose reference is the command (not those still
    walking the gait of the command before): mean absolute error [m/s] and the fraction of them within 5 %
    of the command; and after each change of the command, steps until the first
    step within 5 % (median over the changes that settled before the next one; how many never did, in runs
    that walked)."""
    errors, relative, settle, unsettled = [], [], [], 0
    for run in runs:
        steps = [_step(s) for s in run["per_step"]]
        for index, s in enumerate(steps):
            if s["measured"] is not None and index > 0 and abs(s["reference"] - s["command"]) <= 1e-9 \
                    and fall_phase(steps, index, window) == "steady":
                errors.append(abs(s["measured"] - s["command"]))
                relative.append(errors[-1] / s["command"])
        for start in (k for k in range(1, len(steps)) if steps[k]["command"] != steps[k - 1]["command"]):
            after = [k - start for k in range(start, len(steps)) if steps[k]["command"] == steps[start]["command"]
                     and steps[k]["measured"] is not None
                     and abs(steps[k]["measured"] - steps[k]["command"]) <= SETTLED * steps[k]["command"]]
            if after:
                settle.append(after[0])
            elif run["walked"]:
                unsettled += 1
    return {"steady_steps": len(errors),
            "mean_abs_error": round(float(np.mean(errors)), 4) if errors else None,
            "within_5_percent": round(float(np.mean(np.array(relative) <= SETTLED)), 3) if errors else None,
            "median_steps_to_settle": float(np.median(settle)) if settle else None,
            "changes_never_settled": unsettled}


def _same_run(run: dict) -> tuple:
    return run["profile"], run["condition"], run["seed"]


def compare(a_runs: list[dict], b_runs: list[dict]) -> dict | None:
    """Two libraries' runs paired by (profile, condition, seed): McNemar's exact test on walked, and the mean
    and range of the paired difference in steps walked (first minus second)."""
    test = paired(a_runs, b_runs, key=_same_run)
    if test is None:
        return None
    b_by_key = {_same_run(r): r for r in b_runs}
    differences = [r["steps"] - b_by_key[_same_run(r)]["steps"] for r in a_runs if _same_run(r) in b_by_key]
    return {**test, "mean_step_difference": round(float(np.mean(differences)), 3),
            "first_more_steps": int(sum(d > 0 for d in differences)),
            "second_more_steps": int(sum(d < 0 for d in differences))}


# ---------------------------------------------------------------------- the study
@dataclass
class SpeedStudyConfig:
    libraries: tuple = ()             # (label, file) pairs
    profiles: tuple = PROFILES
    conditions: tuple = CONDITIONS
    seeds: int = 20                   # seeds per random condition; deterministic ones run seed 0 only
    workers: int = 1
    window: int = WINDOW
    rules: SteeringRules = field(default_factory=SteeringRules)
    command: str = ""
    ray_address: str | None = None


def library_for(weights: tuple[float, float], robot: str, folder: Path) -> Path:
    """The speed library of ``weights``: the robot's packaged one when it has those weights, else
    ``folder/<robot>_speed_w1_W1_w2_W2.npz``, built there when missing (about a minute for a planar biped)."""
    packaged = speed_library.library_file(robot)
    if packaged.exists() and library_weights(packaged) == tuple(float(w) for w in weights):
        return packaged
    path = Path(folder) / f"{robot}_speed_w1_{weights[0]:g}_w2_{weights[1]:g}.npz"
    if not path.exists():
        path.parent.mkdir(parents=True, exist_ok=True)
        speed_library.build_library(path, robot=robot, weights=weights, verbose=False)
    return path


def library_weights(path) -> tuple[float, float] | None:
    """The (w1, w2) of a speed library's entries; None when they disagree."""
    weights = {(float(e.w1), float(e.w2)) for _, e in speed_library.library_speeds(GaitLibrary.load(path))}
    return weights.pop() if len(weights) == 1 else None


def library_figures(path) -> dict:
    """What the planner says of a library's gaits: speeds, ``||S_e||_2``, torque cost, peak torque, step
    durations (range over the entries)."""
    gaits = load_library(str(path)).gaits

    def span(key, digits=3):
        values = [float(g.metrics[key]) for g in gaits if isinstance(g.metrics.get(key), (int, float))]
        return [round(min(values), digits), round(max(values), digits)] if values else None

    return {"entries": len(gaits), "speeds": [gait_speed(gaits[0]), gait_speed(gaits[-1])],
            "saltation_norm": span("saltation_norm"), "torque_cost": span("torque_cost"),
            "max_torque": span("max_torque", 1), "step_duration": span("step_duration")}


def weights_label(weights) -> str:
    return "mixed weights" if weights is None else f"({weights[0]:g}, {weights[1]:g})"


def study_cells(config: SpeedStudyConfig):
    """``(key, kwargs)`` of every run: library x profile x condition x seed."""
    for _, path in config.libraries:
        for profile in config.profiles:
            for condition in config.conditions:
                for seed in range(config.seeds if condition.random else 1):
                    key = f"{Path(path).name}|{profile.spec}|{condition.spec}|{seed}"
                    yield key, {"library": str(path), "profile": profile.spec, "condition": condition.spec,
                                "seed": seed, "rules": config.rules, "window": config.window}


def run_speed_study(out, config: SpeedStudyConfig, progress: Progress | None = None) -> dict:
    """Every run of the study (cached in ``out/speed_runs.jsonl``), then ``speed.json`` and ``speed.md``."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    progress = progress or Progress.quiet()
    started = time.perf_counter()
    cache_file = out / RUNS_FILE
    cache = _read_cache(cache_file)
    cells = list(study_cells(config))
    missing = [(key, kwargs) for key, kwargs in cells if key not in cache]
    progress.start("speed-profile runs", len(missing))
    with cache_file.open("a") as stream:
        def report(key, record):
            cache[key] = {**record, "key": key}
            stream.write(json.dumps(cache[key]) + "\n")
            stream.flush()

        run_cells(walk_profile, missing, report, workers=config.workers, ray_address=config.ray_address,
                  progress=progress)
    runs = [cache[key] for key, _ in cells]
    summary = summarise(runs, config)
    summary["timing"] = {"study_wall_s": round(time.perf_counter() - started, 1), "runs": len(runs),
                         "runs_this_invocation": len(missing),
                         "simulated_run_wall_s": round(sum(r["wall_s"] for r in runs), 1)}
    summary["machine"] = (f"{platform.node()} ({platform.processor() or platform.machine()}, "
                          f"{os.cpu_count() or 1} CPUs), Python {platform.python_version()}")
    (out / "speed.json").write_text(json.dumps(summary, indent=1))
    (out / "speed.md").write_text(markdown(summary))
    write_figure(out / FIGURE, summary)
    return summary


def _read_cache(path: Path) -> dict:
    cache = {}
    if path.exists():
        for line in path.read_text().splitlines():
            if line.strip():
                record = json.loads(line)
                cache[record["key"]] = record
    return cache


def summarise(runs: list[dict], config: SpeedStudyConfig) -> dict:
    labels = {str(path): label for label, path in config.libraries}
    by_label = {label: [r for r in runs if labels[r["library"]] == label] for label, _ in config.libraries}
    libraries = []
    for label, path in config.libraries:
        mine = by_label[label]
        libraries.append({
            "label": label, "file": str(path), "gaits": library_figures(path), "overall": survival(mine),
            "profiles": {p.name: survival([r for r in mine if r["profile"] == p.spec]) for p in config.profiles},
            "cells": {f"{p.name}, {c.spec}": survival([r for r in mine if r["profile"] == p.spec
                                                        and r["condition"] == c.spec])
                      for p in config.profiles for c in config.conditions},
            "exposure": exposure(mine, config.window),
            "exposure_wide": exposure(mine, WIDE * config.window),
            "speed_error_flat": speed_error([r for r in mine if r["condition"] == "flat"], config.window),
            "speed_error": speed_error(mine, config.window),
            "blend_errors": int(sum(r["blend_errors"] for r in mine)),
            "failures": _failure_kinds(mine)})
    comparisons = []
    for (a, _), (b, _) in combinations(config.libraries, 2):
        row = {"first": a, "second": b, "all": compare(by_label[a], by_label[b]),
               "per_profile": {p.name: compare([r for r in by_label[a] if r["profile"] == p.spec],
                                               [r for r in by_label[b] if r["profile"] == p.spec])
                               for p in config.profiles},
               "per_condition": {c.spec: compare([r for r in by_label[a] if r["condition"] == c.spec],
                                                 [r for r in by_label[b] if r["condition"] == c.spec])
                                 for c in config.conditions}}
        comparisons.append(row)
    robots = sorted({load_library(str(path)).gaits[0].robot for _, path in config.libraries})
    rules = {**asdict(config.rules), "carry": {robot: config.rules.carry_for(robot) for robot in robots}}
    settings = {"profiles": [p.spec for p in config.profiles], "conditions": [c.spec for c in config.conditions],
                "seeds": config.seeds, "workers": config.workers, "window": config.window,
                "rules": rules, "command": config.command}
    return {"config": settings, "libraries": libraries, "comparisons": comparisons}


def _failure_kinds(runs: list[dict]) -> dict:
    kinds = {}
    for run in runs:
        if not run["walked"]:
            kinds[_reason(run["failure"])] = kinds.get(_reason(run["failure"]), 0) + 1
    return dict(sorted(kinds.items()))


# ---------------------------------------------------------------------- report
def write_figure(path: Path, report: dict) -> None:
    """Survival per profile and condition (Wilson 95 % intervals), and falls per 100 steps by phase."""
    plt = _pyplot()
    libraries = report["libraries"]
    cells = list(libraries[0]["cells"]) if libraries else []
    figure, (left, right) = plt.subplots(1, 2, figsize=(12, 4.2), gridspec_kw={"width_ratios": [3, 1]})
    width = 0.8 / max(len(libraries), 1)
    for i, (color, lib) in enumerate(zip(COLORS, libraries, strict=False)):
        xs = np.arange(len(cells)) + (i - (len(libraries) - 1) / 2) * width
        values = [lib["cells"][name] for name in cells]
        ys = np.array([v["survival"] for v in values])
        errors = np.clip([ys - [v["wilson_low"] for v in values], np.array([v["wilson_high"] for v in values]) - ys],
                         0.0, None)
        left.bar(xs, ys, width, yerr=errors, color=color, alpha=0.8, capsize=1.5, label=lib["label"],
                 error_kw={"elinewidth": 0.7})
        rates = [lib["exposure"][phase]["falls_per_100_steps"] or 0.0 for phase in PHASES]
        right.bar(np.arange(len(PHASES)) + (i - (len(libraries) - 1) / 2) * width, rates, width, color=color,
                  alpha=0.8)
    left.set_xticks(np.arange(len(cells)), cells, fontsize=6, rotation=35, ha="right")
    left.set_ylabel("survival (walked the profile)", fontsize=8)
    left.set_ylim(0.0, 1.05)
    left.legend(fontsize=7, title="(w1, w2)", title_fontsize=7, ncol=len(libraries), loc="lower center",
                bbox_to_anchor=(0.5, 1.0))
    right.set_xticks(np.arange(len(PHASES)), PHASES, fontsize=8)
    right.set_ylabel("falls per 100 steps started", fontsize=8)
    for panel in (left, right):
        panel.grid(alpha=0.3, axis="y")
    figure.suptitle("Speed profiles with libraries of different weightings (MuJoCo; Wilson 95 % intervals)",
                    fontsize=9)
    figure.tight_layout()
    figure.savefig(path, dpi=72)
    plt.close(figure)


def _survival_text(cell: dict | None) -> str:
    if not cell:
        return "-"
    return f"{cell['walked']}/{cell['n']} [{cell['wilson_low']:.2f}, {cell['wilson_high']:.2f}]"


def _pair_text(cell: dict | None) -> str:
    if not cell:
        return "-"
    return (f"{cell['only_first_walked']} / {cell['only_second_walked']} (p {cell['p']:.3g}); "
            f"steps {cell['mean_step_difference']:+.2f}")


def markdown(report: dict) -> str:
    config, libraries = report["config"], report["libraries"]
    lines = ["# Speed changes: survival of speed libraries of different weightings (MuJoCo)", "",
             "Generated by (from the repository root):", "", "```", config["command"] or "hzd-evaluate speed-study",
             "```", "", f"Machine: {report['machine']}. Wall time of this invocation: "
             f"{report['timing']['study_wall_s']} s ({config['workers']} worker(s); {report['timing']['runs']} runs, "
             f"{report['timing']['runs_this_invocation']} run now, the others from `{RUNS_FILE}`); the simulated "
             f"runs, summed: {report['timing']['simulated_run_wall_s']} s.", "",
             "Each run: the profile's speeds commanded in turn (NAME=speeds@steps held/rate limit per step), the "
             "gait for each step from the library as the controller node steers it (clamp, rate limit, the "
             f"step-to-step regulator {config['rules']}, checked blends), MuJoCo, `HzdController` with the node's "
             f"defaults, safety clamps off; it *survived* when it walked every step. Random conditions: "
             f"{config['seeds']} seeds (the same seed: the same terrain and gap draw for every library); "
             "deterministic ones: one run. Survival with Wilson 95 % intervals.", "",
             "Profiles: " + ", ".join(f"`{p}`" for p in config["profiles"]) + ".", "",
             "## The libraries", "", "Ranges over each library's entries (the planner's figures).", "",
             "| library | file | entries | speeds [m/s] | saltation norm ‖S_e‖₂ | torque cost | peak torque [N m] "
             "| step duration [s] |", "|---|---|---|---|---|---|---|---|"]
    for lib in libraries:
        g = lib["gaits"]
        lines.append(f"| {lib['label']} | `{Path(lib['file']).name}` | {g['entries']} | " + " | ".join(
            "-" if value is None else f"{_f(value[0])}-{_f(value[1])}" for value in (
                g["speeds"], g["saltation_norm"], g["torque_cost"], g["max_torque"], g["step_duration"])) + " |")
    lines += ["", "## Survival", "", "| library | all runs | " + " | ".join(
        p.split("=")[0] for p in config["profiles"]) + " |", "|---|---|" + "---|" * len(config["profiles"])]
    for lib in libraries:
        lines.append(f"| {lib['label']} | {_survival_text(lib['overall'])} | " + " | ".join(
            _survival_text(cell) for cell in lib["profiles"].values()) + " |")
    cell_names = list(libraries[0]["cells"]) if libraries else []
    lines += ["", "Per profile and condition (walked/runs [Wilson 95 %]):", "",
              "| profile / condition | " + " | ".join(lib["label"] for lib in libraries) + " |",
              "|---|" + "---|" * len(libraries)]
    for name in cell_names:
        lines.append(f"| {name} | " + " | ".join(_survival_text(lib["cells"][name]) for lib in libraries) + " |")
    lines += ["", "## Paired, run by run", "",
              "Same profile, condition and seed. McNemar's exact test: runs only the first walked / only the "
              "second walked (two-sided p); steps: mean paired difference of steps walked (first minus second).", "",
              "| first vs second | all runs | " + " | ".join(p.split("=")[0] for p in config["profiles"]) + " |",
              "|---|---|" + "---|" * len(config["profiles"])]
    for row in report["comparisons"]:
        lines.append(f"| {row['first']} vs {row['second']} | {_pair_text(row['all'])} | " + " | ".join(
            _pair_text(cell) for cell in row["per_profile"].values()) + " |")
    lines += ["", "Per condition:", "", "| first vs second | " + " | ".join(config["conditions"]) + " |",
              "|---|" + "---|" * len(config["conditions"])]
    for row in report["comparisons"]:
        lines.append(f"| {row['first']} vs {row['second']} | " + " | ".join(
            _pair_text(cell) for cell in row["per_condition"].values()) + " |")
    lines += ["", "## Where the falls happen", "",
              f"A step is *switch* when it is within {config['window']} steps of the step where the reference "
              f"(the rate-limited command) last changed, *start* in the first {config['window']} steps before any "
              f"change, else *steady*; and the same with a window of {WIDE * config['window']} steps. Falls / "
              "steps started in that phase (falls per 100 steps).", "",
              f"| library | window {config['window']}: start | switch | steady | window "
              f"{WIDE * config['window']}: start | switch | steady |", "|---|---|---|---|---|---|---|"]
    for lib in libraries:
        lines.append(f"| {lib['label']} | " + " | ".join(
            f"{cell['falls']} / {cell['steps']} ({_f(cell['falls_per_100_steps'])})"
            for part in ("exposure", "exposure_wide") for cell in lib[part].values()) + " |")
    lines += ["", "## Speed tracking", "",
              "Measured mean speed per step (hip travel between footstrikes over the step's time) against the "
              "command: mean |error| over the steady steps, fraction of them within 5 %, "
              "median steps from a command change to the first step within 5 %, changes that never settled "
              "before the next one (runs that walked).", "",
              "| library | flat: mean abs error [m/s] | within 5 % | steps to 5 % | never settled | all "
              "conditions: mean abs error | within 5 % | steps to 5 % | never settled |", "|---|---|---|---|---|---|"
              "---|---|---|"]
    for lib in libraries:
        row = [lib["label"]]
        for part in ("speed_error_flat", "speed_error"):
            e = lib[part]
            row += [_f(e["mean_abs_error"]), _f(e["within_5_percent"]), _f(e["median_steps_to_settle"]),
                    str(e["changes_never_settled"])]
        lines.append("| " + " | ".join(row) + " |")
    lines += ["", "## Failures", ""]
    for lib in libraries:
        lines.append(f"- {lib['label']}: {lib['failures'] or 'none'}; refused blends (walked the nearest entry): "
                     f"{lib['blend_errors']}")
    lines += ["", f"![survival]({FIGURE})", "",
              f"Every number is in `speed.json`; every run, with its per-step speeds, in `{RUNS_FILE}`."]
    return "\n".join(lines) + "\n"
