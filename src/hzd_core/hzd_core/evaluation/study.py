"""The paper's AMBER-3M experiments, re-run in simulation: three weightings, every terrain, every measure.

``run_study(out_dir, config)`` plans (or loads from ``out_dir/gaits``) the gaits for the weightings
(w1, w2) = (1, 0), (1, 1), (0, 1), then for each gait:

* closed-loop runs through :class:`HzdController` in MuJoCo and in the exact hybrid model on flat
  ground, a 1 degree slope up and down, a 2 cm step up and down, rough terrain (seeds), and a push on
  flat ground (zero-dynamics convergence);
* the Poincare spectral radius of the ideal closed loop (:mod:`.poincare`);
* the first passage on rough terrain of increasing amplitude (:mod:`.first_passage`, MuJoCo);

and writes ``results.md`` (tables + the exact command), ``results.json`` (every number) and PNG
figures (phase portraits per terrain with mean and 1-sigma band, time to failure vs torque squared
with 2-sigma ellipses, robustness measures vs ||S_e||_2) into ``out_dir``.
"""

from __future__ import annotations

import json
import math
import platform
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from hzd_core.control.config import DEFAULT_KD, DEFAULT_KP
from hzd_core.evaluation import figures
from hzd_core.evaluation.closed_loop import evaluate_gait
from hzd_core.evaluation.first_passage import DEFAULT_AMPLITUDES, DEFAULT_MAX_STEPS, DEFAULT_SEEDS, first_passage
from hzd_core.evaluation.parallel import run_jobs
from hzd_core.evaluation.poincare import StepFailed, poincare_analysis
from hzd_core.gait import Gait
from hzd_core.progress import Progress

AMBER_WEIGHTS = ((1.0, 0.0), (1.0, 1.0), (0.0, 1.0))
TERRAINS = (
    ("flat", "flat"),
    ("slope +1 deg", "slope:1"),
    ("slope -1 deg", "slope:-1"),
    ("step +2 cm", "step:0.02@1"),
    ("step -2 cm", "step:-0.02@1"),
)


@dataclass
class StudyConfig:
    weights: tuple = AMBER_WEIGHTS
    steps: int = 20                      # steps per terrain run
    engines: tuple = ("mujoco", "hybrid")
    rough_amplitude: float = 0.01        # m, the "random rough terrain" runs
    rough_seeds: tuple = (0, 1, 2)
    push: str = "push:0.3@5"             # on flat ground: +0.3 m/s forward at step 5
    first_passage_amplitudes: tuple = DEFAULT_AMPLITUDES
    first_passage_seeds: tuple = DEFAULT_SEEDS
    first_passage_steps: int = DEFAULT_MAX_STEPS
    num_nodes: int | None = None         # planner collocation nodes (None: the planner's default)
    safety: bool = False                 # the hardware safety clamps (see closed_loop); off in simulation
    workers: int = 1
    replan: bool = False
    command: str = ""                    # the command line that ran the study, printed in results.md


@dataclass
class GaitEntry:
    label: str
    w1: float
    w2: float
    path: str
    metrics: dict
    runs: dict = field(default_factory=dict)       # (engine, terrain label) -> EvaluationResult
    poincare: dict | None = None
    poincare_error: str = ""
    first_passage: dict | None = None
    first_passage_points: list = field(default_factory=list)
    safety_violation: str | None = None
    diagnostics: dict = field(default_factory=dict)


def gait_label(w1: float, w2: float) -> str:
    return f"(w1, w2) = ({w1:g}, {w2:g})"


def gait_file_name(robot: str, w1: float, w2: float, num_nodes: int | None = None, speed: float | None = None) -> str:
    name = f"{robot}_w1_{w1:g}_w2_{w2:g}"
    if speed is not None:
        name += f"_v_{speed:g}"
    if num_nodes is not None:
        name += f"_n{num_nodes}"
    return name + ".yaml"


def plan_or_load(directory: Path, w1: float, w2: float, *, num_nodes=None, speed=None, replan=False,
                 time_limit: float = 120.0) -> Gait:
    """The gait of a request that names no robot (the paper's AMBER-3M): its cached gait file, named for the
    request's robot, if there is one (and not ``replan``), else planned and saved atomically."""
    from hzd_core.planning import PlanRequest, plan_gait

    request = PlanRequest(w1=w1, w2=w2, num_nodes=num_nodes, speed=speed, time_limit=time_limit)
    path = Path(directory) / gait_file_name(request.robot, w1, w2, num_nodes, speed)
    if path.is_file() and not replan:
        return Gait.load(path)
    result = plan_gait(request)
    if not result.success:
        raise RuntimeError(f"planning {gait_label(w1, w2)} failed: {result.message}")
    result.gait.save(path)
    return result.gait


def _nominal_safety_violation(gait: Gait) -> str | None:
    """Does the planned motion itself leave the controller's hardware safety ranges?"""
    from hzd_core.control import SafetyLimits, load_model

    limits = SafetyLimits.from_model(load_model(gait.model_file), gait.coordinates)
    for q in np.asarray(gait.trajectory["q"]):
        problem = limits.violation(q)
        if problem:
            return problem
    return None


def planned_diagnostics(gait: Gait) -> dict:
    """Numbers of the planned trajectory itself, computed here from its nodes (independent of the planner's
    metrics): the step's torque integral, the lowest interior swing-foot height, the lowest normal force."""
    from hzd_core.planar.model import amber_model

    trajectory = gait.trajectory
    t, u, q = (np.asarray(trajectory[key]) for key in ("t", "u", "q"))
    torque_integral = float(np.sum(0.5 * (np.sum(u[1:] ** 2, axis=1) + np.sum(u[:-1] ** 2, axis=1)) * np.diff(t)))
    model = amber_model()
    heights = [float(model.swing_foot(node)[1]) for node in q[1:-1]]
    force = np.asarray(trajectory.get("contact_force", np.full((len(t), 2), np.nan)))
    return {"planned_torque_squared_per_step": torque_integral,
            "min_interior_swing_height": min(heights) if heights else None,
            "min_normal_force": float(np.min(force[:, 1])) if force.size else None}


def _terrain_runs(config: StudyConfig):
    runs = list(TERRAINS)
    runs += [(f"rough {config.rough_amplitude * 100:g} cm #{seed}", f"rough:{config.rough_amplitude}:{seed}")
             for seed in config.rough_seeds]
    return runs


def _evaluate(gait, label, engine, terrain, steps, perturbation, safety):
    result = evaluate_gait(gait, terrain=terrain, steps=steps, engine=engine, perturbation=perturbation,
                           safety=safety, name=label)
    return result


def _poincare(gait):
    try:
        return poincare_analysis(gait).summary(), ""
    except StepFailed as error:
        return None, str(error)


def _first_passage(gait, config):
    result = first_passage(gait, amplitudes=config.first_passage_amplitudes, seeds=config.first_passage_seeds,
                           max_steps=config.first_passage_steps, safety=config.safety)
    return result.summary()


def run_study(out_dir, config: StudyConfig | None = None, *, log=print, progress: Progress | None = None) -> dict:
    """Run everything and write the report; returns the JSON-able results (also ``results.json``)."""
    config = config or StudyConfig()
    progress = progress or Progress.quiet()
    out_dir = Path(out_dir)
    gait_dir = out_dir / "gaits"
    started = time.perf_counter()
    entries = []
    progress.start("gaits planned or loaded", len(config.weights))
    for w1, w2 in config.weights:
        gait = plan_or_load(gait_dir, w1, w2, num_nodes=config.num_nodes, replan=config.replan)
        entry = GaitEntry(gait_label(w1, w2), w1, w2, gait_file_name(gait.robot, w1, w2, config.num_nodes),
                          dict(gait.metrics), safety_violation=_nominal_safety_violation(gait),
                          diagnostics=planned_diagnostics(gait))
        entries.append((entry, gait))
        log(f"gait {entry.label}: ||S_e||_2 = {gait.metrics.get('saltation_norm', float('nan')):.4g}, "
            f"torque cost = {gait.metrics.get('torque_cost', float('nan')):.4g}")
        progress.advance()
    planned = time.perf_counter() - started

    terrain_runs = _terrain_runs(config)
    jobs, keys = [], []
    for index, (entry, gait) in enumerate(entries):
        for engine in config.engines:
            for label, terrain in terrain_runs:
                jobs.append((_evaluate, dict(gait=gait, label=entry.label, engine=engine, terrain=terrain,
                                             steps=config.steps, perturbation=None, safety=config.safety)))
                keys.append((index, engine, label))
            jobs.append((_evaluate, dict(gait=gait, label=entry.label, engine=engine, terrain="flat",
                                         steps=config.steps, perturbation=config.push, safety=config.safety)))
            keys.append((index, engine, "push"))
        jobs.append((_poincare, dict(gait=gait)))
        keys.append((index, "poincare", ""))
        jobs.append((_first_passage, dict(gait=gait, config=config)))
        keys.append((index, "first_passage", ""))
    log(f"running {len(jobs)} jobs on {config.workers} worker(s)")
    progress.start("runs", len(jobs))
    outcomes = run_jobs(jobs, workers=config.workers, progress=progress)
    simulated_steps, simulation_wall = 0, 0.0
    for (index, kind, label), outcome in zip(keys, outcomes, strict=True):
        entry = entries[index][0]
        if kind == "poincare":
            entry.poincare, entry.poincare_error = outcome
        elif kind == "first_passage":
            entry.first_passage = outcome
        else:
            entry.runs[(kind, label)] = outcome
            simulated_steps += outcome.steps
            simulation_wall += outcome.wall_time
    wall = time.perf_counter() - started
    report = _report(entries, config, terrain_runs, wall=wall, planning_wall=planned,
                     simulated_steps=simulated_steps, simulation_wall=simulation_wall)
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "results.json").write_text(json.dumps(report, indent=1, default=_json_default))
    _write_figures(out_dir, entries, config, terrain_runs)
    (out_dir / "results.md").write_text(_markdown(report, config))
    log(f"study done in {wall:.1f} s: {out_dir / 'results.md'}")
    return report


def _json_default(value):
    if isinstance(value, (np.floating, np.integer)):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    raise TypeError(type(value))


def _report(entries, config, terrain_runs, *, wall, planning_wall, simulated_steps, simulation_wall) -> dict:
    gaits = []
    for entry, _ in entries:
        metrics = entry.metrics
        runs = {f"{engine}/{label}": result.summary() for (engine, label), result in entry.runs.items()}
        gaits.append({
            "label": entry.label, "w1": entry.w1, "w2": entry.w2, "file": f"gaits/{entry.path}",
            "saltation_norm": metrics.get("saltation_norm"), "torque_cost": metrics.get("torque_cost"),
            "max_torque": metrics.get("max_torque"), "step_length": metrics.get("step_length"),
            "step_duration": metrics.get("step_duration"), "mean_speed": metrics.get("mean_speed"),
            "num_nodes": metrics.get("num_nodes"), "nominal_safety_violation": entry.safety_violation,
            **entry.diagnostics,
            "poincare": entry.poincare, "poincare_error": entry.poincare_error,
            "first_passage": entry.first_passage, "runs": runs,
        })
    return {"config": {key: value for key, value in asdict(config).items()}, "gaits": gaits,
            "terrains": [label for label, _ in terrain_runs] + ["push"],
            "timing": {"study_wall_s": round(wall, 1), "planning_or_loading_s": round(planning_wall, 1),
                       "simulated_steps": simulated_steps, "simulation_wall_s": round(simulation_wall, 1),
                       "steps_per_wall_second": round(simulated_steps / simulation_wall, 1)
                       if simulation_wall else None},
            "machine": f"{platform.node()} ({platform.processor() or platform.machine()}, "
                       f"{__import__('os').cpu_count()} cores), Python {platform.python_version()}"}


def _write_figures(out_dir, entries, config, terrain_runs):
    for engine in config.engines:
        panels = [(label, [(entry.label, entry.runs.get((engine, label))) for entry, _ in entries])
                  for label, _ in terrain_runs[:6]]
        panels.append(("flat, push " + config.push, [(entry.label, entry.runs.get((engine, "push")))
                                                       for entry, _ in entries]))
        figures.phase_portraits(out_dir / f"phase_portraits_{engine}.png", panels,
                                title=f"AMBER-3M zero dynamics per terrain ({engine}; mean step, 1-sigma band)")
    groups = []
    for entry, _ in entries:
        points = []
        for (engine, _label), result in entry.runs.items():
            if engine == "mujoco":
                points.append((result.torque_squared_per_step, result.steps))
        groups.append((entry.label, points))
    # Steps, not seconds: the gaits' step durations differ, so "20 steps" is a different time for each.
    figures.time_vs_torque(out_dir / "time_to_failure_vs_torque.png", groups,
                           title="AMBER-3M, MuJoCo: every terrain/push run (2-sigma ellipses)",
                           ylabel=f"steps until failure (cap {config.steps})")
    rows = [{"label": entry.label, "saltation_norm": entry.metrics.get("saltation_norm", math.nan),
             "spectral_radius": (entry.poincare or {}).get("spectral_radius"),
             "first_passage": (entry.first_passage or {}).get("mean_steps")} for entry, _ in entries]
    figures.robustness_vs_saltation(out_dir / "robustness_vs_saltation.png", rows,
                                    title="Independent robustness measures vs the planned ||S_e||_2")


def _fmt(value, digits=4):
    if value is None:
        return "-"
    if isinstance(value, float):
        if not math.isfinite(value):
            return "-"
        return f"{value:.{digits}g}"
    return str(value)


def _outcome(run: dict | None) -> str:
    if run is None:
        return "-"
    return f"walked {run['steps']}" if run["walked"] else f"**fell** {run['steps']}"


def _markdown(report: dict, config: StudyConfig) -> str:
    gaits = report["gaits"]
    lines = ["# AMBER-3M robustness study (simulation)", "",
             "Generated by one command (run from the repository root):", "", "```",
             config.command or "hzd-evaluate study --out docs/results", "```", "",
             "(from a source checkout, without the colcon install: `PYTHONPATH=src/hzd_core:src/hzd_planner "
             ".venv/bin/python -m hzd_planner.evaluate_cli` with the same arguments)", "",
             f"Machine: {report['machine']}. Study wall time: {report['timing']['study_wall_s']} s "
             f"({config.workers} worker(s)); simulation throughput "
             f"{report['timing']['steps_per_wall_second']} simulated steps per wall second per worker.", "",
             f"Controller: `HzdController` with the node's defaults (kp = {DEFAULT_KP:g}, kd = {DEFAULT_KD:g}, "
             f"feed-forward, output filter, 60 N m limit); "
             f"hardware safety clamps {'on' if config.safety else 'off'} (see below). "
             f"Runs of {config.steps} steps; a run 'walked' when it completed them.", "",
             "## Gaits and independent robustness measures", "",
             "| gait | ||S_e||_2 | torque cost | planned int u^2 dt [N^2 m^2 s] | max torque [N m] | step [m] / [s] "
             "| min interior swing height [mm] / min normal force [N] | Poincare rho (ideal loop) "
             "| first passage: mean steps (cap " + str(config.first_passage_steps) + ") | survival per amplitude "
             + str([f"{a * 100:g} cm" for a in config.first_passage_amplitudes]).replace("'", "") + " |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for g in gaits:
        poincare = g["poincare"] or {}
        passage = g["first_passage"] or {}
        rho = _fmt(poincare.get("spectral_radius")) if g["poincare"] else f"no step: {g['poincare_error']}"
        if g["poincare"] and (poincare.get("fixed_point_residual") or 0) > 1e-6:
            rho += f" (no fixed point: residual {_fmt(poincare['fixed_point_residual'], 2)})"
        clearance = g.get("min_interior_swing_height")
        lines.append(f"| {g['label']} | {_fmt(g['saltation_norm'])} | {_fmt(g['torque_cost'])} | "
                     f"{_fmt(g.get('planned_torque_squared_per_step'))} | "
                     f"{_fmt(g['max_torque'], 3)} | {_fmt(g['step_length'], 3)} / {_fmt(g['step_duration'], 3)} | "
                     f"{_fmt(None if clearance is None else clearance * 1e3, 3)} / "
                     f"{_fmt(g.get('min_normal_force'), 3)} | "
                     f"{rho} | {_fmt(passage.get('mean_steps'))} +- {_fmt(passage.get('standard_error'), 2)} | "
                     f"{passage.get('survival_per_amplitude', '-')} |")
    lines += ["", "torque cost = the planner's own normalised torque metric (`metrics.torque_cost` of the gait file). "
              "planned int u^2 dt: the same quantity recomputed here from the gait's nodes (trapezoid), directly "
              "comparable with the simulated torque^2 per step below. min interior swing height / normal force: the "
              "planned swing foot's lowest height at the nodes strictly inside the step, and the lowest stance normal "
              "force. rho: largest |eigenvalue| of the step-to-step Jacobian at the fixed point (central "
              "differences, exact hybrid model, the planner's IO-linearising closed loop, continuous time).", ""]
    for engine in config.engines:
        lines += [f"## Closed-loop runs: {engine}", "",
                  "| gait | " + " | ".join(report["terrains"]) + " | torque^2 per step, flat [N^2 m^2 s] | "
                  "push: convergence factor / steps to 10 % |",
                  "|---|" + "---|" * (len(report["terrains"]) + 2)]
        for g in gaits:
            cells = [_outcome(g["runs"].get(f"{engine}/{label}")) for label in report["terrains"]]
            flat = g["runs"].get(f"{engine}/flat") or {}
            push = g["runs"].get(f"{engine}/push") or {}
            lines.append(f"| {g['label']} | " + " | ".join(cells) +
                         f" | {_fmt(flat.get('torque_squared_per_step'))} | "
                         f"{_fmt(push.get('convergence_factor'), 3)} / {_fmt(push.get('steps_to_converge'))} |")
        lines += ["", "Failures:", ""]
        for g in gaits:
            for label in report["terrains"]:
                run = g["runs"].get(f"{engine}/{label}")
                if run and not run["walked"]:
                    lines.append(f"- {g['label']}, {label}: {run['failure']} (t = {_fmt(run['time_to_failure'], 3)} s)")
        lines.append("")
    lines += ["## Survives what the (1, 0) gait does not?", ""]
    lines += _comparison(gaits, report["terrains"], config.engines)
    lines += ["", "## Hardware safety clamps", "",
              "The controller node checks the lab's safety ranges (amber3m.yaml `safety`); these runs "
              f"{'apply' if config.safety else 'do not apply'} them. Whether the *planned* motion stays inside "
              "them:", ""]
    for g in gaits:
        lines.append(f"- {g['label']}: {g['nominal_safety_violation'] or 'inside'}")
    lines += ["", "## Figures", "",
              *[f"![phase portraits {engine}](phase_portraits_{engine}.png)" for engine in config.engines],
              "", "![time to failure vs torque](time_to_failure_vs_torque.png)", "",
              "![robustness vs saltation](robustness_vs_saltation.png)", "",
              "Every number above is in `results.json`; gait files in `gaits/`."]
    return "\n".join(lines) + "\n"


def _comparison(gaits, terrains, engines) -> list[str]:
    base = next((g for g in gaits if g["w2"] == 0), None)
    if base is None:
        return ["(no w2 = 0 gait in this study)"]
    lines = []
    for g in gaits:
        if g is base:
            continue
        for engine in engines:
            better = [t for t in terrains if _walked(g, engine, t) and not _walked(base, engine, t)]
            worse = [t for t in terrains if _walked(base, engine, t) and not _walked(g, engine, t)]
            lines.append(f"- {g['label']} vs {base['label']} ({engine}): survives where (1, 0) falls: "
                         f"{', '.join(better) or 'none'}; falls where (1, 0) survives: {', '.join(worse) or 'none'}.")
        fp, fp_base = (g["first_passage"] or {}).get("mean_steps"), (base["first_passage"] or {}).get("mean_steps")
        lines.append(f"- first passage: {_fmt(fp)} vs {_fmt(fp_base)} mean steps on rough terrain.")
    return lines


def _walked(g, engine, terrain) -> bool:
    run = g["runs"].get(f"{engine}/{terrain}")
    return bool(run and run["walked"])
