"""The paper's exoskeleton experiment: time to failure vs torque squared, per weighting, over wearers.

Every Atalante gait file (one per wearer x weighting; the weighting is read from the file) is walked
on flat ground in MuJoCo through the node's controller for at most ``max_time`` = 20 s; failure is the
COM below 0.4 m. Each run is a marker at (torque squared per step, time until failure -- 20 s when it
did not fail); each weighting gets a 2-sigma ellipse (the paper's Fig. "exo_sim"). Writes
``atalante.md``, ``atalante.json`` and ``atalante_time_vs_torque.png`` into ``out_dir``.

The gaits come from the exoskeleton's 3D gait optimisation: :func:`plan_study_gaits` plans the
paper's three weightings for ``count`` seeded random wearers (one job per wearer, in parallel,
resumable: existing gait files are kept). Per wearer the saltation-only gait (0, 1e6) starts from
that wearer's (1e-6, 1e6) gait -- the two optima differ by a 1e-12 torque weight, so IPOPT needs
~20 iterations instead of ~400 from the torque gait. Other weightings (``weights``) can be added;
e.g. the balanced (1, 1e-3) where both normalised cost terms count.
"""

from __future__ import annotations

import dataclasses
import json
from collections import defaultdict
from pathlib import Path

from hzd_core.evaluation import figures
from hzd_core.evaluation.closed_loop import evaluate_gait
from hzd_core.evaluation.parallel import run_jobs
from hzd_core.gait import Gait
from hzd_core.progress import Progress

MAX_TIME = 20.0          # s, the paper's cap
STUDY_WEIGHTS = ((1e-6, 0.0), (1e-6, 1e6), (0.0, 1e6))     # the paper's Atalante weightings (w1, w2)


def study_gait_name(index: int, w1: float, w2: float) -> str:
    return f"atalante_subject{index}_w1_{w1:g}_w2_{w2:g}.yaml"


def _plan_subject(index: int, subject: dict, out_dir: str, time_limit: float, weights) -> list[dict]:
    """The weightings for one wearer, in order; a (0, w2) gait warm-starts from the last gait with w2 > 0."""
    from hzd_core.planning import PlanRequest, plan_gait

    records, robust = [], None
    for w1, w2 in weights:
        path = Path(out_dir) / study_gait_name(index, w1, w2)
        record = {"subject": index, "w1": w1, "w2": w2, "file": str(path)}
        if path.is_file():
            gait = Gait.load(path)
            record.update(status="kept", wall_time=gait.metrics.get("wall_time"),   # of the solve that made it
                          iterations=gait.metrics.get("iterations"))
        else:
            guess = robust if w1 == 0 and robust is not None else None
            result = plan_gait(PlanRequest(robot="atalante", w1=w1, w2=w2, subject=subject, time_limit=time_limit,
                                           initial_guess=guess))
            record.update(status="planned" if result.success else "failed", message=result.message,
                          wall_time=round(result.wall_time, 2), iterations=result.iterations,
                          warm_started=guess is not None)
            gait = result.gait
            if gait is not None:
                gait.save(path)
        if gait is not None:
            record.update(saltation_norm=gait.metrics.get("saltation_norm"),
                          torque_cost=gait.metrics.get("torque_cost"))
            robust = gait if w2 > 0 else robust
        records.append(record)
    return records


def plan_study_gaits(out_dir, *, count: int = 6, seed: int = 0, time_limit: float = 900.0, workers: int = 1,
                     weights=STUDY_WEIGHTS, progress: Progress | None = None) -> list[dict]:
    """Gait files for ``count`` random wearers (``random_subjects(count, seed)``) x ``weights``."""
    from hzd_core.human import random_subjects

    Path(out_dir).mkdir(parents=True, exist_ok=True)
    subjects = [dataclasses.asdict(subject) for subject in random_subjects(count, seed)]
    weights = [(float(w1), float(w2)) for w1, w2 in weights]
    jobs = [(_plan_subject, dict(index=i, subject=subject, out_dir=str(out_dir), time_limit=time_limit,
                                 weights=weights))
            for i, subject in enumerate(subjects)]
    progress = progress or Progress.quiet()
    progress.start(f"wearers planned ({len(weights)} gaits each)", len(jobs))
    records = [record for subject_records in run_jobs(jobs, workers=workers, progress=progress)
               for record in subject_records]
    (Path(out_dir) / "planning.json").write_text(json.dumps(records, indent=1, default=str))
    return records


def _run(path: str, max_time: float) -> dict:
    gait = Gait.load(path)
    steps = int(max_time / gait.step_duration) + 10      # time-capped, not step-capped
    result = evaluate_gait(gait, terrain="flat", steps=steps, max_time=max_time, record_every=20)
    fell = not result.walked and not result.reached_time_cap
    time_walked = result.time_to_failure if fell else max_time
    subject = (gait.targets or {}).get("subject")
    if isinstance(subject, dict):
        subject = f"{subject['height']:.2f} m, {subject['mass']:.0f} kg"
    return {"file": str(path), "w1": gait.weights.get("w1"), "w2": gait.weights.get("w2"),
            "subject": subject or "empty exoskeleton",
            "time_to_failure": time_walked, "fell": fell, "steps": result.steps,
            "torque_squared_per_step": result.torque_squared_per_step,
            "nominal_torque_cost": gait.metrics.get("torque_cost"), "failure": result.failure}


def run_atalante_study(gait_files, out_dir, *, max_time: float = MAX_TIME, workers: int = 1,
                       command: str = "", progress: Progress | None = None) -> list[dict]:
    paths = [str(p) for p in gait_files]
    for path in paths:
        if Gait.load(path).robot != "atalante":
            raise ValueError(f"{path} is not an Atalante gait")
    progress = progress or Progress.quiet()
    progress.start("runs", len(paths))
    rows = run_jobs([(_run, dict(path=p, max_time=max_time)) for p in paths], workers=workers, progress=progress)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    groups = defaultdict(list)
    for row in rows:
        groups[f"(w1, w2) = ({row['w1']:g}, {row['w2']:g})"].append(
            (row["torque_squared_per_step"], row["time_to_failure"]))
    figures.time_vs_torque(out_dir / "atalante_time_vs_torque.png", list(groups.items()),
                           title=f"Atalante, MuJoCo, flat ground: {len(rows)} runs (2-sigma ellipses)")
    (out_dir / "atalante.json").write_text(json.dumps(rows, indent=1, default=str))
    lines = ["# Atalante: time to failure vs torque squared", "", "```", command or "hzd-evaluate atalante-study ...",
             "```", "", "| gait file | (w1, w2) | subject | time to failure [s] | steps | torque^2 per step |",
             "|---|---|---|---|---|---|"]
    for row in rows:
        lines.append(f"| {Path(row['file']).name} | ({row['w1']:g}, {row['w2']:g}) | {row['subject']} | "
                     f"{row['time_to_failure']:.2f}{'' if row['fell'] else ' (cap)'} | {row['steps']} | "
                     f"{row['torque_squared_per_step']:.4g} |")
    lines += ["", "![time vs torque](atalante_time_vs_torque.png)", ""]
    (out_dir / "atalante.md").write_text("\n".join(lines))
    return rows
