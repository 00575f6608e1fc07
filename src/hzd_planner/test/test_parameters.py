"""planner_node's parameters from the command line: ``--help`` describes them and serves nothing; a bad value
ends the start with one line that names the parameter and a non-zero exit, no traceback."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from hzd_planner.parameters import PARAMETERS


def planner_node(*arguments: str, timeout: float = 60.0) -> subprocess.CompletedProcess:
    environment = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    return subprocess.run([sys.executable, "-m", "hzd_planner.node", *arguments], capture_output=True, text=True,
                          timeout=timeout, env=environment)


def test_help_lists_every_parameter_and_exits_without_serving():
    finished = planner_node("--help")
    assert finished.returncode == 0, finished.stderr
    assert "serving" not in finished.stdout + finished.stderr
    for spec in PARAMETERS:
        assert spec.name in finished.stdout and spec.description[:40] in finished.stdout, spec.name
    assert "[1, 64]" in finished.stdout and "changes at runtime" in finished.stdout


BAD_VALUES = {
    "max_queued_solves:=abc": "max_queued_solves",
    "max_queued_solves:=-5": "max_queued_solves",
    "max_queued_solves:=0": "max_queued_solves",
    "max_parallel_solves:=0": "max_parallel_solves",
    "cache_dir:=/proc/nope": "cache_dir",
    "cache_dir:=": "cache_dir",             # no value at all: rcl cannot parse the rule
    "preload_gaits:=5": "preload_gaits",
}


@pytest.mark.parametrize("override", list(BAD_VALUES))
def test_a_bad_value_is_one_line_naming_the_parameter(override, tmp_path):
    cache = [] if override.startswith("cache_dir") else ["-p", f"cache_dir:={tmp_path / 'cache'}"]
    finished = planner_node("--ros-args", *cache, "-p", override)
    assert finished.returncode == 2, finished.stdout + finished.stderr
    lines = finished.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("planner_node: ") and BAD_VALUES[override] in lines[0], lines
    assert "Traceback" not in finished.stdout + finished.stderr
    assert "serving" not in finished.stdout + finished.stderr
