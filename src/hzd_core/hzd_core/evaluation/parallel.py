"""Run independent evaluation jobs in parallel: serially, in local processes, or as Ray tasks.

Every job is ``(function, kwargs)`` with a module-level function and picklable arguments, so the
same job list runs serially (``workers=1``, no processes: easiest to debug), in a local process
pool, or on a Ray cluster.

* :func:`run_jobs`: results in order (the studies that need all of them at once).
* :func:`run_cells`: the runner of the gait library (:mod:`.library`) and the reality-gap study
  (:mod:`.gap`): ``function(**kwargs)`` for every ``(key, kwargs)`` cell, each result handed to
  ``report(key, result)`` *in the calling process as soon as it finishes* (in completion order), so
  the caller writes it to disk at once: a stopped run keeps everything that finished, and the caller
  resumes by leaving out the keys it already has (that is the whole resume protocol; the runner keeps
  no state). A cell that raises -- or whose worker process or Ray task dies -- goes to
  ``failed(key, error)``; without that callback the error propagates.

Both take an optional :class:`hzd_core.progress.Progress`, advanced once per finished job or cell
(failed ones too), in the calling process: the caller starts its phase, the runner counts.

``ray_address``: ``"local"`` starts a private single-machine cluster on the loopback interface without
the dashboard (tests, laptops); anything else (``"auto"``, ``"ray://host:10001"``) connects to an
existing cluster. ``ray`` is imported only then (``ros2_ws/requirements.txt`` pins it; it is not
needed otherwise). Ray workers send the results back, so they need no shared disk.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterable
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, as_completed, wait

from hzd_core.progress import Progress

RAY_MISSING = ("--ray-address needs the 'ray' package, which is not installed in this environment "
               "(pip install 'ray[default]'); without it, use --workers N for local processes")


def default_workers() -> int:
    return max(1, (os.cpu_count() or 1))


def _call(job):
    function, kwargs = job
    return function(**kwargs)


def run_jobs(jobs: list, *, workers: int = 1, progress: Progress | None = None) -> list:
    """Results of ``function(**kwargs)`` for every job, in order."""
    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    finished = progress.advance if progress is not None else _ignore
    if workers == 1 or len(jobs) <= 1:
        results = []
        for job in jobs:
            results.append(_call(job))
            finished()
        return results
    with ProcessPoolExecutor(max_workers=min(workers, len(jobs))) as pool:
        futures = [pool.submit(_call, job) for job in jobs]
        for _ in as_completed(futures):
            finished()
        return [future.result() for future in futures]


def _ignore(*_) -> None:
    pass


def run_cells(function: Callable, cells: Iterable[tuple], report: Callable, *, workers: int = 1,
              ray_address: str | None = None, failed: Callable | None = None,
              progress: Progress | None = None) -> int:
    """``function(**kwargs)`` for every ``(key, kwargs)`` in ``cells``; see the module. Returns how many ran."""
    cells = list(cells)
    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    finished = progress.advance if progress is not None else _ignore

    def on_result(key, result):
        report(key, result)
        finished()

    def on_error(key, error):
        if failed is None:
            raise error
        failed(key, error)
        finished()

    if not cells:
        return 0
    if ray_address:
        _run_ray(function, cells, on_result, on_error, ray_address)
    elif workers == 1 or len(cells) == 1:
        for key, kwargs in cells:
            try:
                result = function(**kwargs)
            except Exception as error:       # noqa: BLE001 -- the caller's callback decides
                on_error(key, error)
                continue
            on_result(key, result)
    else:
        with ProcessPoolExecutor(max_workers=min(workers, len(cells))) as pool:
            pending = {pool.submit(function, **kwargs): key for key, kwargs in cells}
            while pending:
                done, _ = wait(pending, return_when=FIRST_COMPLETED)
                for future in done:
                    key = pending.pop(future)
                    try:
                        result = future.result()
                    except Exception as error:   # the cell raised or its worker process died  # noqa: BLE001
                        on_error(key, error)
                        continue
                    on_result(key, result)
    return len(cells)


def ray_init(address: str):
    """Connect to (or, for ``"local"``, start) a Ray cluster; returns the ``ray`` module."""
    try:
        import ray
    except ImportError:
        raise RuntimeError(RAY_MISSING) from None
    options = {"_node_ip_address": "127.0.0.1", "include_dashboard": False} if address == "local" else {}
    ray.init(address=address, ignore_reinit_error=True, log_to_driver=False, **options)
    return ray


def _run_ray(function, cells, on_result, on_error, address) -> None:
    ray = ray_init(address)
    try:
        remote = ray.remote(_call)
        pending = {remote.remote((function, kwargs)): key for key, kwargs in cells}
        while pending:
            done, _ = ray.wait(list(pending), num_returns=1)
            for reference in done:
                key = pending.pop(reference)
                try:
                    result = ray.get(reference)
                except Exception as error:   # the cell raised, or its task or node died  # noqa: BLE001
                    on_error(key, error)
                    continue
                on_result(key, result)
    finally:
        ray.shutdown()
