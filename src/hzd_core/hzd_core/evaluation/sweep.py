"""The trade-off sweep over w2/w1 (the paper's future work): torque cost against robustness.

For each ratio r the gait is planned with (w1, w2) = (1, r) (``inf`` means (0, 1)); its robustness is
the first passage on rough terrain (mean steps to failure, MuJoCo, the node's controller) and, as a
second opinion, the Poincare spectral radius of the ideal closed loop. The Pareto front keeps the
weightings no other beats on both planned torque cost (lower) and first passage (higher). The
recommendation is the cheapest weighting on the front that walks on flat ground and whose robustness
cannot be told apart from the best one's: within one standard error of the best mean first passage
(the runs are few and the mean is censored at the step cap, so smaller differences are noise).
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass
from pathlib import Path

from hzd_core.evaluation import figures
from hzd_core.evaluation.closed_loop import evaluate_gait
from hzd_core.evaluation.first_passage import DEFAULT_AMPLITUDES, DEFAULT_MAX_STEPS, DEFAULT_SEEDS, first_passage
from hzd_core.evaluation.parallel import run_jobs
from hzd_core.evaluation.poincare import StepFailed, poincare_analysis
from hzd_core.evaluation.study import plan_or_load
from hzd_core.progress import Progress

DEFAULT_RATIOS = (0.0, 0.003, 0.01, 0.03, 0.1, 0.3, 1.0, 3.0, math.inf)


@dataclass
class SweepConfig:
    ratios: tuple = DEFAULT_RATIOS
    amplitudes: tuple = DEFAULT_AMPLITUDES
    seeds: tuple = DEFAULT_SEEDS
    max_steps: int = DEFAULT_MAX_STEPS
    num_nodes: int | None = None
    workers: int = 1
    replan: bool = False
    command: str = ""


def weights_of(ratio: float) -> tuple[float, float]:
    return (0.0, 1.0) if math.isinf(ratio) else (1.0, float(ratio))


def _label(ratio: float) -> str:
    return "w1=0" if math.isinf(ratio) else f"{ratio:g}"


def _evaluate_weighting(gait, ratio, config):
    passage = first_passage(gait, amplitudes=config.amplitudes, seeds=config.seeds, max_steps=config.max_steps)
    flat = evaluate_gait(gait, terrain="flat", steps=config.max_steps, safety=False)
    try:
        rho = poincare_analysis(gait).spectral_radius
    except StepFailed:
        rho = None
    metrics = gait.metrics
    return {"ratio": ratio, "label": _label(ratio), "w1": weights_of(ratio)[0], "w2": weights_of(ratio)[1],
            "saltation_norm": metrics.get("saltation_norm"), "torque_cost": metrics.get("torque_cost"),
            "max_torque": metrics.get("max_torque"), "robustness": passage.mean_steps,
            "robustness_standard_error": passage.standard_error,
            "survival_per_amplitude": passage.summary()["survival_per_amplitude"],
            "spectral_radius": rho, "walks_flat": flat.walked, "flat_steps": flat.steps,
            "flat_torque_squared_per_step": flat.torque_squared_per_step}


def pareto_front(points: list[dict]) -> list[int]:
    """Indices of points not dominated in (lower torque_cost, higher robustness)."""
    front = []
    for i, p in enumerate(points):
        dominated = any(q["torque_cost"] <= p["torque_cost"] and q["robustness"] >= p["robustness"]
                        and (q["torque_cost"] < p["torque_cost"] or q["robustness"] > p["robustness"])
                        for j, q in enumerate(points) if j != i)
        if not dominated:
            front.append(i)
    return front


def recommend(points: list[dict], front: list[int]) -> tuple[int | None, str]:
    candidates = [i for i in front if points[i]["walks_flat"]]
    if not candidates:
        return None, "no weighting on the Pareto front walks on flat ground"
    best = max(candidates, key=lambda i: points[i]["robustness"])
    error = points[best].get("robustness_standard_error")
    error = error if error is not None and math.isfinite(error) else 0.0
    good = [i for i in candidates if points[i]["robustness"] >= points[best]["robustness"] - error]
    choice = min(good, key=lambda i: points[i]["torque_cost"])
    p, b = points[choice], points[best]
    if choice == best:
        reason = (f"w2/w1 = {p['label']} is the most robust weighting that walks on flat ground ({p['robustness']:.3g} "
                  f"+- {error:.2g} mean steps on rough terrain) and no cheaper weighting on the Pareto front comes "
                  f"within one standard error of it; its price is a torque cost of {p['torque_cost']:.4g} (max "
                  f"{p['max_torque']:.3g} N m).")
    else:
        reason = (f"w2/w1 = {p['label']} is the cheapest weighting on the Pareto front (torque cost "
                  f"{p['torque_cost']:.4g}) whose robustness ({p['robustness']:.3g} mean steps on rough terrain) is "
                  f"within one standard error ({error:.2g}) of the most robust weighting that walks on flat ground "
                  f"(w2/w1 = {b['label']}: {b['robustness']:.3g}); more torque buys no robustness these runs can "
                  "measure.")
    return choice, reason


def run_sweep(out_dir, config: SweepConfig | None = None, *, log=print, progress: Progress | None = None) -> dict:
    config = config or SweepConfig()
    progress = progress or Progress.quiet()
    out_dir = Path(out_dir)
    started = time.perf_counter()
    gaits, failed = [], []
    progress.start("gaits planned or loaded", len(config.ratios))
    for ratio in config.ratios:
        w1, w2 = weights_of(ratio)
        try:
            gaits.append((ratio, plan_or_load(out_dir / "gaits", w1, w2, num_nodes=config.num_nodes,
                                              replan=config.replan)))
        except RuntimeError as error:
            failed.append({"ratio": _label(ratio), "error": str(error)})
            log(f"ratio {_label(ratio)}: {error}")
        progress.advance()
    # one weighting per job keeps every worker busy (a weighting's runs take about the same time)
    jobs = [(_evaluate_weighting, dict(gait=gait, ratio=ratio, config=config)) for ratio, gait in gaits]
    progress.start("weightings evaluated", len(jobs))
    points = run_jobs(jobs, workers=config.workers, progress=progress)
    front = pareto_front(points)
    choice, reason = recommend(points, front)
    wall = time.perf_counter() - started
    report = {"points": points, "pareto_front": [points[i]["label"] for i in front],
              "recommended": points[choice]["label"] if choice is not None else None, "reason": reason,
              "planning_failures": failed, "wall_s": round(wall, 1)}
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "tradeoff.json").write_text(json.dumps(report, indent=1, default=str))
    write_sweep_figures(out_dir, report)
    (out_dir / "tradeoff.md").write_text(_markdown(report, points, front, config))
    log(f"sweep done in {wall:.1f} s: {out_dir / 'tradeoff.md'}")
    return report


def write_sweep_figures(out_dir, report: dict | None = None) -> None:
    """The Pareto front and the robustness measures against ||S_e||_2 across the sweep's gaits (from
    ``report`` or ``out_dir/tradeoff.json``)."""
    out_dir = Path(out_dir)
    report = report or json.loads((out_dir / "tradeoff.json").read_text())
    points = report["points"]
    front = [i for i, p in enumerate(points) if p["label"] in report["pareto_front"]]
    recommended = next((i for i, p in enumerate(points) if p["label"] == report["recommended"]), None)
    figures.pareto(out_dir / "tradeoff_pareto.png", points, front, recommended=recommended,
                   title="w2/w1 sweep: planned torque cost vs first passage (MuJoCo)")
    rows = [{"label": f"w2/w1={p['label']}", "saltation_norm": p["saltation_norm"],
             "spectral_radius": p["spectral_radius"], "first_passage": p["robustness"]} for p in points]
    figures.robustness_vs_saltation(out_dir / "tradeoff_robustness_vs_saltation.png", rows,
                                    title="Sweep: Poincare spectral radius and first passage vs ||S_e||_2 "
                                          f"({len(points)} gaits)")


def _fmt(value, digits=4):
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "-"
    return f"{value:.{digits}g}" if isinstance(value, float) else str(value)


def _markdown(report, points, front, config) -> str:
    lines = ["# Trade-off sweep over w2/w1 (AMBER-3M)", "", "Generated by:", "", "```",
             config.command or "hzd-evaluate sweep --out docs/results", "```", "",
             "(from a source checkout, without the colcon install: `PYTHONPATH=src/hzd_core:src/hzd_planner "
             ".venv/bin/python -m hzd_planner.evaluate_cli` with the same arguments)", "",
             f"Wall time {report['wall_s']} s. Robustness = mean steps before failure on rough terrain "
             f"(amplitudes {[f'{a * 100:g} cm' for a in config.amplitudes]}, seeds {list(config.seeds)}, cap "
             f"{config.max_steps} steps; MuJoCo, HzdController with the node's defaults).".replace("'", ""), "",
             "| w2/w1 | (w1, w2) | ||S_e||_2 | torque cost | max torque | first passage | survival per amplitude "
             "| rho (ideal) | walks flat | Pareto |", "|---|---|---|---|---|---|---|---|---|---|"]
    for i, p in enumerate(points):
        lines.append(f"| {p['label']} | ({p['w1']:g}, {p['w2']:g}) | {_fmt(p['saltation_norm'])} | "
                     f"{_fmt(p['torque_cost'])} | {_fmt(p['max_torque'], 3)} | {_fmt(p['robustness'], 3)} +- "
                     f"{_fmt(p.get('robustness_standard_error'), 2)} | "
                     f"{p['survival_per_amplitude']} | {_fmt(p['spectral_radius'], 3)} | "
                     f"{'yes' if p['walks_flat'] else 'no (' + str(p['flat_steps']) + ' steps)'} | "
                     f"{'yes' if i in front else ''} |")
    lines += ["", f"**Recommended:** {report['recommended']}. {report['reason']}", ""]
    if report["planning_failures"]:
        lines += ["Planning failures: " + "; ".join(f"{f['ratio']}: {f['error']}" for f in report["planning_failures"]),
                  ""]
    lines += ["![Pareto front](tradeoff_pareto.png)", "",
              "![robustness vs saltation across the sweep](tradeoff_robustness_vs_saltation.png)", ""]
    return "\n".join(lines) + "\n"
