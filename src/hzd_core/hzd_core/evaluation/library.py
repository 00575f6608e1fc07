"""Gait libraries at scale: plan every cell of a grid (speeds x weights x subjects), in parallel.

    cells = grid(robot="amber3m", speeds=[0.4, 0.6], weights=[(1, 0), (1, 1)])
    summary = build_library(cells, out_dir, workers=2)              # local processes
    summary = build_library(cells, out_dir, ray_address="auto")     # a Ray cluster

* Resumable: a cell whose gait file exists is skipped (re-running a stopped build finishes it).
* Atomic: each gait is written by :meth:`Gait.save` (temporary file + rename) by the driver, as soon as
  its cell is solved (workers send the gait back, so Ray nodes need no shared disk).
* Failures are recorded, not fatal: ``failures.json`` lists every cell that did not give a gait (and
  why); it is rewritten atomically after each cell, so a killed build keeps what it learnt. A
  failed cell is retried on the next run (unless ``retry_failed=False``).
* ``library.json`` indexes the cells and their files.

The cells run on :func:`hzd_core.evaluation.parallel.run_cells` (shared with the reality-gap study):
local processes, or with ``ray_address`` the same cell function as Ray tasks (``ray`` is imported
only then).
"""

from __future__ import annotations

import json
import time
import traceback
from dataclasses import asdict, dataclass
from pathlib import Path

from hzd_core.evaluation.parallel import run_cells
from hzd_core.files import write_atomic
from hzd_core.robots import DEFAULT_ROBOT

FAILURES_FILE = "failures.json"
INDEX_FILE = "library.json"


@dataclass(frozen=True)
class LibraryCell:
    robot: str
    w1: float
    w2: float
    speed: float | None = None
    subject: int | None = None       # index into the library's subjects (exoskeleton wearers)
    num_nodes: int | None = None
    time_limit: float = 60.0

    @property
    def name(self) -> str:
        parts = [self.robot, f"w1_{self.w1:g}", f"w2_{self.w2:g}"]
        if self.speed is not None:
            parts.append(f"v_{self.speed:g}")
        if self.subject is not None:
            parts.append(f"subject_{self.subject}")
        if self.num_nodes is not None:
            parts.append(f"n{self.num_nodes}")
        return "_".join(parts)

    @property
    def file_name(self) -> str:
        return self.name + ".yaml"


def grid(*, robot: str = DEFAULT_ROBOT, speeds=(None,), weights=((1.0, 1.0),), subjects=(None,),
         num_nodes: int | None = None, time_limit: float = 60.0) -> list[LibraryCell]:
    """Every combination of speed x weighting x subject."""
    return [LibraryCell(robot, float(w1), float(w2), None if v is None else float(v), s, num_nodes, time_limit)
            for v in speeds for (w1, w2) in weights for s in subjects]


def plan_cell(cell: LibraryCell, subjects: list | None = None) -> dict:
    """Plan one cell; never raises (a failure comes back as a record). The gait comes back in the record
    (``record["gait"]``) and the driver writes it: Ray workers on other machines need no shared disk."""
    started = time.perf_counter()
    try:
        from hzd_core.planning import PlanRequest, plan_gait

        subject = None
        if cell.subject is not None:
            subject = (subjects or [])[cell.subject] if subjects and cell.subject < len(subjects) else {
                "index": cell.subject}
        request = PlanRequest(robot=cell.robot, w1=cell.w1, w2=cell.w2, speed=cell.speed, num_nodes=cell.num_nodes,
                              time_limit=cell.time_limit, subject=subject)
        result = plan_gait(request)
        if not result.success:
            return _record(cell, "failed", started, error=f"{result.status}: {result.message}")
        metrics = result.gait.metrics
        return _record(cell, "planned", started, file=cell.file_name, gait=result.gait,
                       saltation_norm=metrics.get("saltation_norm"), torque_cost=metrics.get("torque_cost"))
    except Exception as error:   # a bad cell must not stop the library: record why  # noqa: BLE001
        return _record(cell, "failed", started, error=f"{type(error).__name__}: {error}",
                       traceback=traceback.format_exc(limit=3))


def _record(cell, status, started, **extra) -> dict:
    return {"cell": asdict(cell), "name": cell.name, "status": status,
            "wall_time": round(time.perf_counter() - started, 3), **extra}


def _write_json_atomic(path: Path, data) -> None:
    write_atomic(path, json.dumps(data, indent=1, default=str))


def _read_json(path: Path, default):
    try:
        return json.loads(path.read_text())
    except (FileNotFoundError, json.JSONDecodeError):
        return default


class _Ledger:
    """failures.json and library.json, updated after every finished cell."""

    def __init__(self, out_dir: Path, cells):
        self.out_dir = out_dir
        self.failures = {f["name"]: f for f in _read_json(out_dir / FAILURES_FILE, [])}
        self.index = {entry["name"]: entry for entry in _read_json(out_dir / INDEX_FILE, {}).get("cells", [])}
        self.cells = cells

    def add(self, record: dict) -> None:
        name = record["name"]
        if record["status"] == "failed":
            self.failures[name] = record
        else:
            self.failures.pop(name, None)
        self.index[name] = {key: record.get(key) for key in ("name", "status", "file", "saltation_norm",
                                                             "torque_cost", "error", "cell")}
        self.flush()

    def flush(self) -> None:
        _write_json_atomic(self.out_dir / FAILURES_FILE, list(self.failures.values()))
        _write_json_atomic(self.out_dir / INDEX_FILE, {"cells": list(self.index.values())})


def build_library(cells: list[LibraryCell], out_dir, *, workers: int = 1, ray_address: str | None = None,
                  subjects: list | None = None, retry_failed: bool = True, log=print) -> dict:
    """Plan every cell not yet in ``out_dir``; see the module docstring. Returns counts and the failures."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    ledger = _Ledger(out_dir, cells)
    todo, skipped = [], 0
    for cell in cells:
        if (out_dir / cell.file_name).is_file():
            skipped += 1
            ledger.index.setdefault(cell.name, {"name": cell.name, "status": "planned", "file": cell.file_name,
                                                "cell": asdict(cell)})
        elif not retry_failed and cell.name in ledger.failures:
            skipped += 1
        else:
            todo.append(cell)
    ledger.flush()
    log(f"library {out_dir}: {len(cells)} cells, {skipped} already done, {len(todo)} to plan")
    started = time.perf_counter()
    records = _plan_records(todo, subjects, workers, ray_address, ledger, log)
    planned = sum(r["status"] == "planned" for r in records)
    failed = [r for r in records if r["status"] == "failed"]
    summary = {"cells": len(cells), "skipped": skipped, "planned": planned, "failed": len(failed),
               "failures": [{"name": r["name"], "error": r.get("error")} for r in failed],
               "wall_time": round(time.perf_counter() - started, 2), "engine": "ray" if ray_address else "processes"}
    log(f"library done: {planned} planned, {len(failed)} failed, {skipped} skipped in {summary['wall_time']} s")
    return summary


def _report(record, ledger, log):
    gait = record.pop("gait", None)
    if gait is not None:
        try:
            gait.save(ledger.out_dir / record["file"])      # atomic: temporary file + rename
        except (OSError, ValueError) as error:
            record.update(status="failed", error=f"could not write the gait: {error}")
    ledger.add(record)
    detail = record.get("file") or record.get("error")
    log(f"  {record['status']:8s} {record['name']} ({record['wall_time']} s): {detail}")


def _plan_records(cells, subjects, workers, ray_address, ledger, log) -> list[dict]:
    """Plan the cells on the shared runner (:func:`.parallel.run_cells`), writing each gait as it comes."""
    by_name = {cell.name: cell for cell in cells}
    records = []

    def report(name, record):
        _report(record, ledger, log)
        records.append(record)

    def failed(name, error):      # a worker process or Ray task died (plan_cell itself never raises)
        report(name, _record(by_name[name], "failed", time.perf_counter(),
                             error=f"{'ray task' if ray_address else 'worker'} died: {error}"))

    run_cells(plan_cell, [(cell.name, {"cell": cell, "subjects": subjects}) for cell in cells], report,
              workers=workers, ray_address=ray_address, failed=failed)
    return records
