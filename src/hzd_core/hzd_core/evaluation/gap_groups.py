"""The reality-gap study pooled per weighting: many gait files (one per wearer) per weighting.

For Atalante every weighting has one gait file per wearer (``hzd-evaluate atalante-gaits``), so a
curve per gait file would be eighteen curves; this report pools the runs of one weighting over its
wearers and seeds instead: per (axis, level) the survival (did not fail before the cap) with its
Wilson 95 % interval and the steps before failure (mean, standard error), per axis the levels pooled
with Fisher's exact test between every two weightings, and the same restricted to the wearers for
whom every weighting walks the nominal model (so that a gait's nominal margin is not counted as
robustness to the gap). Written by :func:`hzd_core.evaluation.gap_study.run_gap_study` when every gait of
the study is an Atalante gait: ``gap.json``, ``gap.md``, ``gap_survival.png``, ``gap_steps.png``.
"""

from __future__ import annotations

import json
import math
import platform
import re
import time
from dataclasses import asdict
from itertools import combinations
from pathlib import Path

import numpy as np

from hzd_core import robots
from hzd_core.evaluation.gap import (
    AXES,
    COMBINED,
    DISPLAY_SCALE,
    MECHANICAL_AXES,
    NETWORK_AXES,
    UNITS,
    _label,
    _reason,
    _selected,
    wilson_interval,
)

NOT_MISMATCH = ("nominal", "protocol")      # runs of the nominal robot (direct loop, or its protocol)
NAMES = {"(1e-06, 0)": "torque only (1e-6, 0)", "(1, 0.001)": "balanced (1, 1e-3)",
         "(1e-06, 1e+06)": "paper (1e-6, 1e6)", "(0, 1e+06)": "saltation only (0, 1e6)"}


def _wearer(file_name: str, gait) -> str:
    """The wearer of a gait: its file's ``subjectN`` (the study's gait names), else height and mass."""
    match = re.search(r"subject(\d+)", file_name)
    if match:
        return f"subject{match.group(1)}"
    subject = (gait.targets or {}).get("subject")
    if isinstance(subject, dict):
        return f"{subject.get('height', 0):.2f} m {subject.get('mass', 0):.0f} kg"
    return "empty"


def pooled(runs: list[dict]) -> dict | None:
    """Survival with its Wilson interval, steps and time before failure, failures by kind."""
    if not runs:
        return None
    walked = sum(bool(r["walked"]) for r in runs)
    low, high = wilson_interval(walked, len(runs))
    steps = np.array([r["steps"] for r in runs], dtype=float)
    fell = [r["time_to_failure"] for r in runs if not r["walked"] and r.get("time_to_failure") is not None]
    kinds = {}
    for r in runs:
        if not r["walked"] and r.get("failure"):
            kind = _reason(r["failure"])
            kinds[kind] = kinds.get(kind, 0) + 1
    return {"n": len(runs), "walked": walked, "survival": round(walked / len(runs), 4),
            "wilson_low": round(low, 3), "wilson_high": round(high, 3), "mean_steps": round(float(steps.mean()), 2),
            "steps_standard_error": round(float(steps.std(ddof=1) / math.sqrt(len(steps))), 2) if len(steps) > 1
            else None, "median_time_to_failure": round(float(np.median(fell)), 2) if fell else None,
            "failure_counts": dict(sorted(kinds.items()))}


def fisher(a: dict | None, b: dict | None) -> float | None:
    """Two-sided Fisher exact p of two pooled survival counts."""
    if not a or not b:
        return None
    from scipy.stats import fisher_exact

    table = [[a["walked"], a["n"] - a["walked"]], [b["walked"], b["n"] - b["walked"]]]
    return float(f"{fisher_exact(table)[1]:.3g}")


def _same_draw(run: dict) -> tuple:
    return run["wearer"], run["axis"], run["level"], run["seed"]


def paired(a_runs: list[dict], b_runs: list[dict], key=_same_draw) -> dict | None:
    """McNemar's exact test on the runs of two weightings matched by ``key`` (default (wearer, axis, level,
    seed): the same wearer's model with the same random draws). Counts of the discordant pairs and the
    two-sided p."""
    from scipy.stats import binomtest

    b_by_key = {key(r): r for r in b_runs}
    pairs = [(r, b_by_key[key(r)]) for r in a_runs if key(r) in b_by_key]
    if not pairs:
        return None
    only_a = sum(bool(a["walked"]) and not b["walked"] for a, b in pairs)
    only_b = sum(bool(b["walked"]) and not a["walked"] for a, b in pairs)
    p = 1.0 if only_a + only_b == 0 else float(binomtest(only_a, only_a + only_b).pvalue)
    return {"pairs": len(pairs), "only_first_walked": only_a, "only_second_walked": only_b, "p": float(f"{p:.3g}")}


def summarise_groups(cache: dict, config, gaits: dict) -> dict:
    records = _selected(cache, config)
    files = {Path(path).name: gait for path, gait in gaits.items()}
    for record in records:
        record["wearer"] = _wearer(record["gait"], files[record["gait"]])
    labels = list(dict.fromkeys(_label(gait) for gait in gaits.values()))
    by_label = {label: [r for r in records if _label(files[r["gait"]]) == label] for label in labels}
    # wearers for whom every weighting walks the nominal model
    walking = {label: {r["wearer"] for r in runs if r["axis"] == "nominal" and r["walked"]}
               for label, runs in by_label.items()}
    out = {"config": asdict(config), "axes": {}, "groups": [], "combined": {f"{k:g}": asdict(v)
                                                                          for k, v in COMBINED.items()}}
    for axis in config.axes:
        out["axes"][axis] = {"levels": list(config.axis_levels(axis)), "random": AXES[axis][1], "unit": UNITS[axis]}
    for label in labels:
        runs = by_label[label]
        mismatched = [r for r in runs if r["axis"] not in NOT_MISMATCH]
        group = {"label": label, "name": NAMES.get(label, label),
                 "files": sorted({r["gait"] for r in runs}), "wearers": sorted({r["wearer"] for r in runs}),
                 "nominal": pooled([r for r in runs if r["axis"] == "nominal"]),
                 "wearers_walking_nominal": sorted(walking[label]),
                 "cells": {}, "axis_pooled": {},
                 "mismatched": pooled(mismatched),
                 "mismatched_nominal_walkers": pooled([r for r in mismatched if r["wearer"] in walking[label]]),
                 "mechanical": pooled([r for r in runs if r["axis"] in MECHANICAL_AXES]),
                 "network": pooled([r for r in runs if r["axis"] in NETWORK_AXES])}
        for axis in config.axes:
            axis_runs = [r for r in runs if r["axis"] == axis]
            for level in config.axis_levels(axis):
                cell = pooled([r for r in axis_runs if r["level"] == level])
                if cell:
                    group["cells"][f"{axis}/{level:g}"] = cell
            group["axis_pooled"][axis] = pooled(axis_runs)
        out["groups"].append(group)
    comparisons = []
    for a, b in combinations(out["groups"], 2):
        a_runs = [r for r in by_label[a["label"]] if r["axis"] not in NOT_MISMATCH]
        b_runs = [r for r in by_label[b["label"]] if r["axis"] not in NOT_MISMATCH]
        # the wearers for whom both weightings walk the nominal model: robustness to the gap, not nominal margin
        both = walking[a["label"]] & walking[b["label"]]
        a_both, b_both = ([r for r in runs if r["wearer"] in both] for runs in (a_runs, b_runs))
        row = {"pair": f"{a['name']} vs {b['name']}",
               "nominal": fisher(a["nominal"], b["nominal"]),
               "mismatched": fisher(a["mismatched"], b["mismatched"]),
               "per_axis": {axis: fisher(a["axis_pooled"][axis], b["axis_pooled"][axis]) for axis in config.axes},
               "paired": paired(a_runs, b_runs),
               "paired_per_axis": {axis: paired([r for r in a_runs if r["axis"] == axis],
                                                [r for r in b_runs if r["axis"] == axis]) for axis in config.axes},
               "wearers_both_walk_nominally": sorted(both),
               "both_walk_nominally": {"first": pooled(a_both), "second": pooled(b_both),
                                       "fisher": fisher(pooled(a_both), pooled(b_both)),
                                       "paired": paired(a_both, b_both)}}
        comparisons.append(row)
    out["comparisons"] = comparisons
    return out


def write_group_figures(out_dir: Path, report: dict, *, robot: str = "Atalante") -> None:
    from hzd_core.evaluation.figures import COLORS, _pyplot

    plt = _pyplot()
    axes = list(report["axes"])
    config = report["config"]
    cap = f"{config['max_time']:g} s" if config.get("max_time") else f"{config['steps']} steps"
    for quantity, filename, ylabel in (("survival", "gap_survival.png", f"survival (no fall in {cap})"),
                                       ("mean_steps", "gap_steps.png", "mean steps before failure")):
        columns = min(4, len(axes))
        rows = math.ceil(len(axes) / columns)
        figure, grid = plt.subplots(rows, columns, figsize=(3.3 * columns, 3.0 * rows), squeeze=False)
        count = len(report["groups"])
        for panel, axis in zip(grid.flat, axes, strict=False):
            scale = DISPLAY_SCALE.get(axis, 1.0)
            levels = report["axes"][axis]["levels"]
            span = max(levels) * scale
            for i, (color, group) in enumerate(zip(COLORS, report["groups"], strict=False)):
                points = [(0.0, group["nominal"])] + [(level * scale, group["cells"].get(f"{axis}/{level:g}"))
                                                      for level in levels]
                points = [(x, c) for x, c in points if c]
                if not points:
                    continue
                xs = np.array([x for x, _ in points]) + 0.015 * (i - (count - 1) / 2) * span
                if quantity == "survival":
                    ys = np.array([c["survival"] for _, c in points])
                    errors = [ys - [c["wilson_low"] for _, c in points], [c["wilson_high"] for _, c in points] - ys]
                else:
                    ys = np.array([c["mean_steps"] for _, c in points])
                    e = np.array([c["steps_standard_error"] or 0.0 for _, c in points])
                    errors = [e, e]
                panel.errorbar(xs, ys, yerr=np.clip(errors, 0, None), fmt="o-", color=color, lw=1.5, ms=4,
                               capsize=2, elinewidth=0.8, label=group["name"])
            n = next((c["n"] for g in report["groups"] for k, c in g["cells"].items() if k.startswith(axis + "/")), 0)
            panel.set_title(f"{axis} ({n} runs/point)", fontsize=9)
            panel.set_xlabel(UNITS[axis] + ("" if axis != "combined" else "; 0 = nominal"), fontsize=8)
            panel.set_ylabel(ylabel, fontsize=8)
            if quantity == "survival":
                panel.set_ylim(-0.05, 1.05)
            panel.grid(alpha=0.3)
        for panel in list(grid.flat)[len(axes):]:
            panel.axis("off")
        grid.flat[0].legend(fontsize=7)
        band = "Wilson 95 % intervals" if quantity == "survival" else "+-1 standard error"
        wearers = len(report["groups"][0]["wearers"]) if report["groups"] else 0
        figure.suptitle(f"{robot} in MuJoCo across the reality gap, {wearers} wearers x {config['seeds']} seeds: "
                        f"{ylabel} ({band}; x = 0: the nominal robot)", fontsize=10)
        figure.tight_layout()
        figure.savefig(out_dir / filename, dpi=72)
        plt.close(figure)


def _p(value) -> str:
    if value is None:
        return "-"
    return "< 1e-4" if value < 1e-4 else f"{value:.2g}"


def _cell_text(cell: dict | None) -> str:
    if not cell:
        return "-"
    return (f"{cell['walked']}/{cell['n']} [{cell['wilson_low']:.2f}, {cell['wilson_high']:.2f}] "
            f"({cell['mean_steps']:g} st)")


def group_markdown(report: dict, *, robot: str = "Atalante") -> str:
    config, groups = report["config"], report["groups"]
    cap = f"{config['max_time']:g} s" if config.get("max_time") else f"{config['steps']} steps"
    where = f"Ray {config['ray_address']}" if config.get("ray_address") else f"{config['workers']} worker(s)"
    lines = [f"# {robot} across the reality gap (MuJoCo), pooled per weighting", "",
             "Generated by (from the repository root):", "", "```", config["command"] or "hzd-evaluate gap", "```",
             "", f"Machine: {report['machine']}. Wall time of this invocation: {report['timing']['study_wall_s']} s "
             f"({where}; runs cached in `gap_runs.jsonl` are not rerun); the simulated runs, summed over the "
             f"invocations that made them: {report['timing']['simulated_run_wall_s']} s.", "",
             f"Each run: one wearer's gait in MuJoCo through `HzdController` (the evaluation's defaults for the "
             f"robot; stale-state limit {config.get('stale_timeout') or 'default'} s), capped at {cap}; it "
             f"*survived* when it did not fall before the cap. Random axes: {config['seeds']} seeds per level and "
             "wearer (a seed is one robot; the same seed at a larger level is the same robot further off); "
             "deterministic axes (delay, lag, protocol): one run per level and wearer. Cells: walked / runs "
             "[Wilson 95 %] (mean steps before failure).", "",
             "| weighting | wearers | nominal |", "|---|---|---|"]
    for g in groups:
        lines.append(f"| {g['name']} | {len(g['wearers'])} | {_cell_text(g['nominal'])} |")
    lines += ["", "## Survival per axis and level", ""]
    for axis, info in report["axes"].items():
        scale = DISPLAY_SCALE.get(axis, 1.0)
        lines += [f"**{axis}** ({info['unit']}{'' if info['random'] else ', deterministic'})", "",
                  "| weighting | " + " | ".join(f"{level * scale:g}" for level in info["levels"]) + " | pooled |",
                  "|---|" + "---|" * (len(info["levels"]) + 1)]
        for g in groups:
            lines.append(f"| {g['name']} | " + " | ".join(_cell_text(g["cells"].get(f"{axis}/{level:g}"))
                                                     for level in info["levels"])
                         + f" | {_cell_text(g['axis_pooled'][axis])} |")
        lines.append("")
    lines += ["## Pooled", "",
              "| weighting | every mismatched run | the wearers it walks nominally: their mismatched runs | "
              "mechanical + sensing axes | network axes (loss, jitter) | median time to failure [s] | failures |",
              "|---|---|---|---|---|---|---|"]
    for g in groups:
        m = g["mismatched"] or {}
        walkers = ", ".join(g["wearers_walking_nominal"]) or "none"
        lines.append(f"| {g['name']} | {_cell_text(g['mismatched'])} | {walkers}: "
                     f"{_cell_text(g['mismatched_nominal_walkers'])} | {_cell_text(g['mechanical'])} | "
                     f"{_cell_text(g['network'])} | {m.get('median_time_to_failure', '-')} | "
                     f"{m.get('failure_counts') or 'none'} |")
    lines += ["", "## Fisher's exact test between weightings (two-sided p)", "",
              "| pair | nominal | every mismatched run | " + " | ".join(report["axes"]) + " |",
              "|---|---|---|" + "---|" * len(report["axes"])]
    for row in report["comparisons"]:
        lines.append(f"| {row['pair']} | {_p(row['nominal'])} | {_p(row['mismatched'])} | "
                     + " | ".join(_p(row["per_axis"][axis]) for axis in report["axes"]) + " |")
    lines += ["", "Restricted to the wearers for whom both weightings walk the nominal model (so that a gait's "
              "nominal margin does not count as robustness to the gap): every mismatched run of those wearers.", "",
              "| pair | wearers | first | second | Fisher p | paired: only first / only second walked (p) |",
              "|---|---|---|---|---|---|"]
    for row in report["comparisons"]:
        both = row["both_walk_nominally"]
        pair_test = both["paired"]
        lines.append(f"| {row['pair']} | {', '.join(row['wearers_both_walk_nominally']) or 'none'} | "
                     f"{_cell_text(both['first'])} | {_cell_text(both['second'])} | {_p(both['fisher'])} | "
                     + ("-" if not pair_test else f"{pair_test['only_first_walked']} / "
                        f"{pair_test['only_second_walked']} ({_p(pair_test['p'])})") + " |")
    lines += ["", "Paired (McNemar's exact test): runs matched by wearer, axis, level and seed -- the same wearer's "
              "model with the same draws; counts of the pairs where only the first / only the second walked, and p.",
              "", "| pair | every mismatched run | " + " | ".join(report["axes"]) + " |",
              "|---|---|" + "---|" * len(report["axes"])]

    def _paired_text(cell):
        return "-" if not cell else f"{cell['only_first_walked']} / {cell['only_second_walked']} (p {_p(cell['p'])})"

    for row in report["comparisons"]:
        lines.append(f"| {row['pair']} | {_paired_text(row['paired'])} | "
                     + " | ".join(_paired_text(row["paired_per_axis"][axis]) for axis in report["axes"]) + " |")
    lines += ["", "Combined severities (every axis at once; with loss or jitter through the driver protocol; "
              "quantisation acts on AMBER-3M only):", "",
              "| severity | " + " | ".join(next(iter(report["combined"].values()))) + " |",
              "|---|" + "---|" * len(next(iter(report["combined"].values())))]
    for severity, values in report["combined"].items():
        lines.append(f"| {severity} | " + " | ".join(f"{v:g}" for v in values.values()) + " |")
    lines += ["", "## Figures", "", "![survival](gap_survival.png)", "", "![steps](gap_steps.png)", "",
              "Every number is in `gap.json`; every run in `gap_runs.jsonl`."]
    return "\n".join(lines) + "\n"


def write_group_report(out_dir: Path, cache: dict, config, gaits: dict, *, started: float, runs_wall: float,
                       log=print) -> dict:
    named = next(iter(gaits.values())).robot
    robot = robots.robot(named).label if robots.is_known(named) else "robot"
    report = summarise_groups(cache, config, gaits)
    report["timing"] = {"study_wall_s": round(time.perf_counter() - started, 1), "runs_wall_s": round(runs_wall, 1),
                        "simulated_run_wall_s": round(sum(r["wall_time"] for r in _selected(cache, config)), 1)}
    report["machine"] = (f"{platform.node()} ({platform.processor() or platform.machine()}, "
                         f"{__import__('os').cpu_count()} cores), Python {platform.python_version()}")
    (out_dir / "gap.json").write_text(json.dumps(report, indent=1))
    write_group_figures(out_dir, report, robot=robot)
    (out_dir / "gap.md").write_text(group_markdown(report, robot=robot))
    log(f"gap study done in {report['timing']['study_wall_s']} s: {out_dir / 'gap.md'}")
    return report
