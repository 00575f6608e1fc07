"""planner_node's parameters: one table with a description, a range, and whether it can change.

The node declares each through ``hzd_ros.parameters`` (``ros2 param describe`` shows the description and
the range; a bad value is refused at start with a message that names the parameter). Only
``max_queued_solves`` changes at runtime (validated, then the new limit holds for the next goal or
request); the others shape the worker processes and the cache, and change with a restart.
"""

from __future__ import annotations

from pathlib import Path

from hzd_ros.parameters import ParameterSpec

from hzd_planner.cache import default_cache_dir

MAX_QUEUED_SOLVES = 64
"""The highest ``max_queued_solves``: the executor keeps a thread for every service request that waits
for its solve, so the limit also bounds the threads."""

PARAMETERS = (
    ParameterSpec("cache_dir", str(default_cache_dir()), "folder of the solved gaits (created if missing)"),
    ParameterSpec("robot_files", [""], "robot description files (YAML over a URDF, docs/robots.md) loaded at "
                  "start: requests may name the robots they describe (their lowercase names), as a packaged "
                  "robot; a file that does not load stops the node with a line naming it and the key"),
    ParameterSpec("preload_gaits", [""], "gait files served for the requests they answer, loaded at start"),
    ParameterSpec("max_parallel_solves", 1, "solver processes at once (the solves share the CPUs)", low=1, high=16),
    ParameterSpec("max_queued_solves", 4, "distinct solves running or waiting at once, goals and service "
                  "requests together; one beyond that is refused at once (a goal rejected, a request answered "
                  "'planner busy')", low=1, high=MAX_QUEUED_SOLVES, runtime=True),
)

BY_NAME = {spec.name: spec for spec in PARAMETERS}


def usable_cache_dir(text: str) -> Path:
    """``cache_dir`` as a folder (created if missing), or ValueError naming the parameter. A folder that exists
    but is read-only is taken: its gaits are served, and a failed write is reported with each answer."""
    if not text.strip():
        raise ValueError("cache_dir is empty: give a folder for the solved gaits")
    path = Path(text).expanduser()
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise ValueError(f"cache_dir {text!r} cannot be created: {error.strerror or error}") from None
    return path
