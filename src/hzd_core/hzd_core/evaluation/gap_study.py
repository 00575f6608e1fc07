"""The study of ``hzd-evaluate gap``: run (or resume) every cell, then report per gait or, for a robot
with wearers (the exoskeleton's: its descriptor says), per weighting pooled over them.

Above both :mod:`hzd_core.evaluation.gap` (the engine, the cells, the per-gait summary) and
:mod:`hzd_core.evaluation.gap_groups` (the pooled report), which it chooses between.
"""

from __future__ import annotations

import json
import os
import platform
import time
from pathlib import Path

from hzd_core import robots
from hzd_core.evaluation.gap import (
    AXES,
    GapConfig,
    _poincare_job,
    _push_job,
    _run_all,
    _selected,
    axis_mismatch,
    markdown,
    summarise,
    write_figures,
)
from hzd_core.evaluation.gap_groups import write_group_report
from hzd_core.gait import Gait
from hzd_core.progress import Progress


def gap_study_robots() -> tuple[str, ...]:
    """The robots whose descriptor gives the gap study's defaults for its gaits (the study takes theirs only)."""
    return tuple(name for name in robots.robot_names() if robots.robot(name).gap_study is not None)


def run_gap_study(out_dir, config: GapConfig, *, log=print, progress: Progress | None = None) -> dict:
    """Run (or resume) the study and write ``gap.json``, ``gap.md`` and the figures into ``out_dir``."""
    if not config.gaits:
        raise ValueError("no gait files given")
    for axis in config.axes:
        if axis not in AXES:
            raise ValueError(f"unknown mismatch axis {axis!r}; expected one of {sorted(AXES)}")
    gaits = {str(path): Gait.load(path) for path in config.gaits}
    names = {gait.robot for gait in gaits.values()}
    studied = gap_study_robots()
    if len(names) > 1 or not names <= set(studied):
        offered = " or ".join(robots.robot(name).label for name in studied)
        raise ValueError(f"the gap study runs {offered} gaits, one robot per study; got {sorted(names)}")
    for axis in config.axes:
        for level in config.axis_levels(axis):
            axis_mismatch(axis, level)          # a bad level (or severity) fails now, not in a worker
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    started = time.perf_counter()
    cache = _run_all(config, out_dir / "gap_runs.jsonl", log, progress or Progress.quiet())
    if robots.robot(next(iter(names))).wearers:       # the exoskeleton's: a gait per wearer and weighting
        return write_group_report(out_dir, cache, config, gaits, started=started, runs_wall=time.perf_counter()
                                  - started, log=log)
    runs_wall = time.perf_counter() - started
    measures_path = out_dir / "gap_measures.json"
    measures = json.loads(measures_path.read_text()) if measures_path.is_file() else {}
    for path in config.gaits:
        name = Path(path).name
        entry = measures.setdefault(name, {})
        if "push" not in entry:
            entry["push"] = _push_job(path)
        if config.poincare and "poincare" not in entry:
            log(f"Poincare analysis of {name}")
            entry["poincare"] = _poincare_job(path)
        measures_path.write_text(json.dumps(measures, indent=1))
    report = summarise(cache, config, gaits, measures)
    report["timing"] = {"study_wall_s": round(time.perf_counter() - started, 1), "runs_wall_s": round(runs_wall, 1),
                        "simulated_run_wall_s": round(sum(r["wall_time"] for r in _selected(cache, config)), 1)}
    report["machine"] = (f"{platform.node()} ({platform.processor() or platform.machine()}, "
                         f"{os.cpu_count()} cores), Python {platform.python_version()}")
    (out_dir / "gap.json").write_text(json.dumps(report, indent=1))
    write_figures(out_dir, report)
    (out_dir / "gap.md").write_text(markdown(report))
    log(f"gap study done in {report['timing']['study_wall_s']} s: {out_dir / 'gap.md'}")
    return report
